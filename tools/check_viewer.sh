#!/usr/bin/env bash
# Renders the HTML viewer of a tiny generated motion in headless Chromium and checks the
# screenshot is not blank: both skeletons' colours and the title's light text must be there.
# Usage: tools/check_viewer.sh OUT.png [timotion-binary]
# Exit 0: looks right; 1: blank or wrong; 77: Chromium is not installed (tests skip).
set -euo pipefail
out=${1:?usage: tools/check_viewer.sh OUT.png [timotion-binary]}
here=$(cd "$(dirname "$0")/.." && pwd)
exe=${2:-$here/build/bin/timotion}
browser=$(command -v chromium || command -v chromium-browser || true)
if [ -z "$browser" ]; then
  echo "check_viewer.sh: chromium is not installed (tools/install-deps.sh --browser): skipping" >&2
  exit 77
fi
work=$(mktemp -d)
trap 'rm -rf "$work"' EXIT
"$exe" make-model --preset tiny-transformer --seed 1 --out "$work/m.safetensors" >/dev/null 2>&1
"$exe" generate --model "$work/m.safetensors" --text "two people greet each other" --frames 60 \
  --steps 10 --out "$work/motion.npy" --html "$work/view.html" 2>"$work/gen.log" ||
  { cat "$work/gen.log" >&2; exit 1; }
# Chromium writes the PNG when the page has loaded; a time budget lets the animation draw.
timeout 120 "$browser" --headless --no-sandbox --disable-gpu --disable-quic --no-first-run \
  --disable-background-networking --disable-component-update --disable-sync \
  --user-data-dir="$work/profile" --virtual-time-budget=2000 --window-size=1000,700 \
  --screenshot="$out" "file://$work/view.html" >"$work/chromium.log" 2>&1 ||
  { tail -5 "$work/chromium.log" >&2; echo "check_viewer.sh: chromium failed" >&2; exit 1; }
[ -s "$out" ] || { echo "check_viewer.sh: no screenshot written" >&2; exit 1; }
/usr/bin/python3 - "$out" <<'PY'
# Pixel census of the screenshot (zlib + numpy only: PNG filters undone by hand).
import sys, zlib, struct
import numpy as np

def read_png(path):
    data = open(path, 'rb').read()
    assert data[:8] == b'\x89PNG\r\n\x1a\n', 'not a PNG'
    pos, idat, w = 8, b'', None
    while pos < len(data):
        n, kind = struct.unpack('>I4s', data[pos:pos + 8])
        body = data[pos + 8:pos + 8 + n]
        if kind == b'IHDR':
            w, h, depth, ctype = struct.unpack('>IIBB', body[:10])
            assert depth == 8 and ctype in (2, 6), f'unsupported PNG: depth {depth} type {ctype}'
            ch = 3 if ctype == 2 else 4
        elif kind == b'IDAT':
            idat += body
        pos += 12 + n
    raw = np.frombuffer(zlib.decompress(idat), np.uint8).reshape(h, 1 + w * ch)
    img = np.zeros((h, w * ch), np.int32)
    prev = np.zeros(w * ch, np.int32)
    for y in range(h):
        f, line = raw[y, 0], raw[y, 1:].astype(np.int32)
        cur = np.zeros(w * ch, np.int32)
        if f in (0, 2):  # None, Up
            cur = (line + (prev if f == 2 else 0)) & 255
        else:  # Sub, Average, Paeth depend on the left neighbour: go pixel by pixel
            for x in range(w * ch):
                a = cur[x - ch] if x >= ch else 0
                b, c = prev[x], (prev[x - ch] if x >= ch else 0)
                if f == 1: p = a
                elif f == 3: p = (a + b) // 2
                else:
                    pa, pb, pc = abs(b - c), abs(a - c), abs(a + b - 2 * c)
                    p = a if pa <= pb and pa <= pc else (b if pb <= pc else c)
                cur[x] = (line[x] + p) & 255
        img[y], prev = cur, cur
    return img.reshape(h, w, ch)[:, :, :3]

img = read_png(sys.argv[1])[:-45]  # the control bar (its slider is blue too) left out
h, w, _ = img.shape
def near(rgb, tol=40):
    return (np.abs(img - np.array(rgb)).sum(axis=2) < tol)
bg = near((0x15, 0x17, 0x1c), 12)
orange, blue = near((0xe8, 0x73, 0x4a)), near((0x4a, 0x9e, 0xe8))
title = (img.min(axis=2) > 170)[: h // 10]  # light text in the top band
ys, xs = np.nonzero(orange | blue)
print(f'{w}x{h}: background {bg.mean():.1%}, person 1 {orange.sum()} px, person 2 {blue.sum()} px, '
      f'title {title.sum()} px')
problems = []
if bg.mean() < 0.5: problems.append('the background is not the viewer\'s')
if orange.sum() < 150: problems.append('person 1 (orange) is missing')
if blue.sum() < 150: problems.append('person 2 (blue) is missing')
if title.sum() < 50: problems.append('no title text')
if len(xs):
    cx, cy = xs.mean() / w, ys.mean() / h
    print(f'skeletons centred at ({cx:.2f}, {cy:.2f}) of the window, spanning '
          f'{(xs.max() - xs.min()) / w:.0%} x {(ys.max() - ys.min()) / h:.0%}')
    if not (0.25 < cx < 0.75 and 0.2 < cy < 0.8): problems.append('the skeletons are off centre')
    if (ys.max() - ys.min()) < 0.2 * h: problems.append('the skeletons are tiny')
    if xs.min() < 0.01 * w and xs.max() > 0.99 * w and ys.min() < 0.01 * h:
        problems.append('the skeletons run off the window')
if problems:
    print('check_viewer.sh: ' + '; '.join(problems), file=sys.stderr)
    sys.exit(1)
PY
echo "check_viewer.sh: $out looks right"
