#!/usr/bin/env python3
"""Times one full sample of this project's PyTorch reference at the released sizes (random seeded
weights, T 210, ddim50, CFG 3.5, 2 threads) and, when the C++ half is available, of
`timotion generate` with the same weights, noise and cond; prints both times, the ratio and the
largest difference.

usage: /usr/bin/python3 perf/compare_pytorch.py --model transformer|intergen|rwkv|mamba
       [--frames 210] [--steps 50] [--cfg 3.5] [--threads 2] [--seed 0] [--batch 1]
       [--work DIR] [--timotion build/bin/timotion] [--no-cpp] [--precision fp32[,bf16]]
       [--official DIR [--rounds N] | --official-seconds S]

The PyTorch side is this project's reference (tools/reference/), not the official code: on the
2-core AMD EPYC it ran slower than the official code (69.1 s against 54.4-60.4 s per TIMotion
sample), so its ratio overstates the engine's gain. --official DIR (a checkout of the official
repository: AIGC-Explorer/TIMotion for transformer, tr3e/InterGen for intergen) times the
official code itself first, in this run, with perf/time_official.py (same sizes, T, steps, CFG
and threads); --official-seconds S gives that time instead, measured in the same session. The
ratio against it is then printed too, as `speedup official/timotion`, and is the one to quote.
--precision fp32,bf16 runs the C++ half once per precision, after the same PyTorch runs.
--rounds N (with --official) repeats the official code's timing and the C++ runs N times,
alternating (official, then timotion per precision; the reference once, in the first round),
and prints every round's ratio and, per precision, their median: the machine's speed drifts
by 10 % within minutes, and a single pair of runs minutes apart carries all of that drift.

The C++ half: writes an official-layout Lightning checkpoint (work/model.ckpt), converts it with
tools/convert_checkpoint.py if present, saves noise.npy / cond.npy and runs
  timotion generate --model M.safetensors --noise noise.npy --cond cond.npy --raw --out y.npy
with OPENBLAS_CORETYPE / OPENBLAS_L2_SIZE removed from its environment (env -u)."""
import argparse
import json
import os
import re
import shutil
import subprocess
import sys
import tempfile
import time

import numpy as np
import torch

ROOT = os.path.dirname(os.path.dirname(os.path.abspath(__file__)))
sys.path.insert(0, os.path.join(ROOT, "tools", "reference"))
import timotion_ref as ref  # noqa: E402

OPENBLAS_VARS = ["OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE"]
# The released / preset sizes (official-models.md, mixers.md "Presets").
PRESETS = {
    "transformer": dict(arch="timotion", mixer="transformer", latent=512, layers=5, heads=16, ff=2048, lpa=True),
    "intergen": dict(arch="intergen", mixer="transformer", latent=1024, layers=8, heads=8, ff=2048, lpa=False),
    "rwkv": dict(arch="timotion", mixer="rwkv", latent=512, layers=8, heads=16, ff=2048, lpa=True),
    "mamba": dict(arch="timotion", mixer="mamba", latent=512, layers=6, heads=1, ff=2048, lpa=True),
}


def build_model(name, seed, clip_layers):
    p = PRESETS[name]
    cfg = dict(arch=p["arch"], mixer=p["mixer"], latent=p["latent"], heads=p["heads"], ff=p["ff"],
               layers=p["layers"], clip_layers=clip_layers, shift=1, direction="bi",
               lpa_first_norms=[[i > 0] for i in range(p["layers"])] if p["lpa"] else None)
    model = ref.build(cfg)
    ref.randomize(model, seed, used_ids=[49406, 49407])
    # Random weights make x0 = net(x) grow with |x| (gain > 1), so 50 DDIM steps would overflow
    # (a trained model's x0 stays bounded by itself): a small output layer keeps the sample
    # finite, so the two outputs can be compared. It changes no cost.
    with torch.no_grad():
        model.decoder.net.out.linear.weight.mul_(0.002)
    return model


def shared_file(*parts):
    shared = os.environ.get("TIMOTION_SHARED") or os.path.join(ROOT, "..", "shared")
    return os.path.join(shared, *parts)


def run_cpp(a, model, noise, cond, work):
    """Returns (seconds, y) or None with a reason printed."""
    exe = a.timotion or os.path.join(ROOT, "build", "bin", "timotion")
    conv = os.path.join(ROOT, "tools", "convert_checkpoint.py")
    if not os.path.exists(exe) or not os.path.exists(conv):
        print(f"C++ half skipped: {'no ' + exe if not os.path.exists(exe) else 'no ' + conv}")
        return None
    ckpt, msf = os.path.join(work, "model.ckpt"), os.path.join(work, "model.safetensors")
    ref.save_lightning(model, ckpt)
    np.save(os.path.join(work, "noise.npy"), noise.numpy())
    np.save(os.path.join(work, "cond.npy"), cond.numpy())
    cmd = [sys.executable, conv, "--ckpt", ckpt, "--vocab", shared_file("data", "clip", "bpe_simple_vocab_16e6.txt.gz"),
           "--mean", shared_file("data", "interhuman", "global_mean.npy"),
           "--std", shared_file("data", "interhuman", "global_std.npy"), "--out", msf]
    helptext = subprocess.run([sys.executable, conv, "--help"], capture_output=True, text=True).stdout
    if "--heads" in helptext and model.cfg["mixer"] == "transformer":
        cmd += ["--heads", str(model.cfg["heads"])]
    r = subprocess.run(cmd, capture_output=True, text=True)
    if r.returncode != 0:
        print(f"C++ half skipped: converter failed: {r.stderr.strip().splitlines()[-1:]}")
        return None
    y = os.path.join(work, "y.npy")
    unset = sum((["-u", v] for v in OPENBLAS_VARS), [])
    gen = ["env", *unset, exe, "generate", "--model", msf, "--noise", os.path.join(work, "noise.npy"),
           "--cond", os.path.join(work, "cond.npy"), "--raw", "--out", y, "--steps", str(a.steps),
           "--cfg", str(a.cfg), "--threads", str(a.threads), "--precision", a.precision]
    t0 = time.time()
    r = subprocess.run(gen, capture_output=True, text=True)
    wall = time.time() - t0
    if r.returncode != 0:
        print(f"C++ half failed ({r.returncode}): {r.stderr.strip()}")
        return None
    # timotion's own line: "...: B x T frames, K steps, cfg S in X s" — the sampling loop alone,
    # the same span the PyTorch half times (text encoding and model loading excluded).
    m = re.search(r"cfg [0-9.]+ in ([0-9.]+) s", r.stderr)
    sec = float(m.group(1)) if m else wall
    return sec, wall, np.load(y)


def blas_in_use():
    """The BLAS library torch has mapped (Debian's torch takes whatever libblas.so.3 points to)."""
    torch.mm(torch.ones(64, 64), torch.ones(64, 64))
    with open("/proc/self/maps") as f:
        libs = {line.split()[-1] for line in f if "blas" in line.lower() and ".so" in line}
    return ", ".join(sorted(os.path.basename(l) for l in libs)) or "unknown"


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--model", choices=sorted(PRESETS), default="transformer")
    ap.add_argument("--frames", type=int, default=210)
    ap.add_argument("--steps", type=int, default=50)
    ap.add_argument("--cfg", type=float, default=3.5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--batch", type=int, default=1)
    ap.add_argument("--clip-layers", type=int, default=1, help="text tower size in the written ckpt (unused by the timing)")
    ap.add_argument("--work", help="folder for the ckpt / model / arrays (default: a temporary one)")
    ap.add_argument("--timotion", help="the C++ executable (default build/bin/timotion)")
    ap.add_argument("--no-cpp", action="store_true")
    ap.add_argument("--precision", default="fp32",
                    help="timotion's matrix products: fp32, bf16, or both as fp32,bf16 (one C++ run each)")
    ap.add_argument("--json", action="store_true")
    ap.add_argument("--rounds", type=int, default=1,
                    help="with --official: N rounds of (official code, timotion per precision), alternating; "
                         "every round's ratio and their median are printed")
    off = ap.add_mutually_exclusive_group()
    off.add_argument("--official", metavar="DIR",
                     help="checkout of the official repository: its own sampling is timed first, in this run")
    off.add_argument("--official-seconds", type=float,
                     help="the official code's seconds per sample, measured in this session: the ratio against it is reported too")
    a = ap.parse_args()
    if a.official_seconds is not None and not a.official_seconds > 0:
        ap.error("--official-seconds must be a positive number of seconds")
    precisions = a.precision.split(",")
    if not precisions or any(p not in ("fp32", "bf16") for p in precisions):
        ap.error(f"--precision: expected fp32, bf16 or fp32,bf16, got {a.precision!r}")
    if a.official and a.model not in ("transformer", "intergen"):
        ap.error("--official: the official code has only the transformer (TIMotion) and intergen models")
    if a.official and a.batch != 1:
        ap.error("--official: the official sampling is timed at batch 1")
    if a.rounds < 1 or a.rounds > 20:
        ap.error("--rounds must be 1 to 20")
    if a.rounds > 1 and not a.official:
        ap.error("--rounds N > 1 needs --official DIR (each round times the official code again)")
    if any(v in os.environ for v in OPENBLAS_VARS):
        # the baseline was measured with both unset, for this command alone
        env = {k: v for k, v in os.environ.items() if k not in OPENBLAS_VARS}
        os.execve(sys.executable, [sys.executable] + sys.argv, env)
    blas = blas_in_use()
    if "openblas" not in blas:
        print(f"warning: torch uses {blas}, not OpenBLAS as the baseline did: run tools/install-deps.sh --perf")
    def time_official():
        # a subprocess, so that the official modules never mix with this project's reference in
        # one interpreter
        cmd = [sys.executable, os.path.join(ROOT, "perf", "time_official.py"), "--official", a.official,
               "--model", a.model, "--frames", str(a.frames), "--steps", str(a.steps), "--cfg", str(a.cfg),
               "--threads", str(a.threads), "--seed", str(a.seed), "--json"]
        r = subprocess.run(cmd, stdout=subprocess.PIPE, text=True)
        if r.returncode != 0:
            sys.exit(f"compare_pytorch: timing the official code failed ({r.returncode})")
        return json.loads(r.stdout.strip().splitlines()[-1])["seconds_official"]

    if a.official:
        # first, while the machine is as it will be for the others
        a.official_seconds = time_official()
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    model = build_model(a.model, a.seed, a.clip_layers)
    net = model.decoder.net
    g = torch.Generator().manual_seed(a.seed + 1)
    noise = torch.randn(a.batch, a.frames, 524, generator=g)
    cond = torch.randn(a.batch, 768, generator=g)
    t0, c0 = time.time(), time.process_time()
    y_ref = ref.ddim_sample(net, noise, cond, K=a.steps, cfg=a.cfg)
    sec_ref, cpu_ref = time.time() - t0, time.process_time() - c0
    res = dict(model=a.model, frames=a.frames, steps=a.steps, threads=a.threads, batch=a.batch,
               params_denoiser=ref.denoiser_parameters(model), seconds_pytorch=sec_ref, cpu_seconds_pytorch=cpu_ref,
               load_average=os.getloadavg()[0], blas=blas, precision=a.precision,
               openblas_env={v: os.environ.get(v) for v in OPENBLAS_VARS}, runs=[])
    if a.official_seconds:
        res["seconds_official"] = a.official_seconds
    print(f"pytorch  {a.model}: {sec_ref:.2f} s per sample, {cpu_ref:.2f} s CPU ({res['params_denoiser'] / 1e6:.2f} M "
          f"denoiser parameters, T {a.frames}, ddim{a.steps}, {a.threads} threads, {blas}, load average "
          f"{res['load_average']:.1f})")
    if not a.no_cpp:
        work = a.work or tempfile.mkdtemp(prefix="compare_pytorch_")
        os.makedirs(work, exist_ok=True)
        try:
            for rnd in range(a.rounds):
                if rnd > 0:
                    print(f"round {rnd + 1} of {a.rounds}", flush=True)
                    a.official_seconds = time_official()
                for prec in precisions:
                    a.precision = prec
                    out = run_cpp(a, model, noise, cond, work)
                    if not out:
                        continue
                    sec_cpp, wall_cpp, y = out
                    diff = float(np.abs(y - y_ref.numpy()).max())
                    rel = diff / float(np.abs(y_ref.numpy()).max())
                    run = dict(precision=prec, seconds_cpp=sec_cpp, wall_seconds_cpp=wall_cpp, ratio=sec_ref / sec_cpp,
                               max_abs_diff=diff, max_rel_diff=rel)
                    print(f"timotion {a.model}: {sec_cpp:.2f} s per sample ({prec}; {wall_cpp:.2f} s wall "
                          f"with process start, model load and text encoding)")
                    print(f"speedup pytorch/timotion {sec_ref / sec_cpp:.2f}x (baseline: this project's reference); "
                          f"max |diff| {diff:.3e} (relative {rel:.3e})")
                    if a.official_seconds:
                        run["ratio_official"] = a.official_seconds / sec_cpp
                        how = "timed in this run" if a.official else "as given"
                        print(f"speedup official/timotion {a.official_seconds / sec_cpp:.2f}x ({prec}; baseline: the "
                              f"official code, {a.official_seconds:.2f} s per sample, {how})", flush=True)
                    if a.rounds > 1:
                        run.update(round=rnd + 1, seconds_official=a.official_seconds)
                    res["runs"].append(run)
                    if len(precisions) == 1 and a.rounds == 1:
                        res.update(run)  # the single-precision fields, as before
        finally:
            if not a.work:
                shutil.rmtree(work, ignore_errors=True)
        if a.rounds > 1:
            res["median_ratio_official"] = {}
            for prec in precisions:
                rs = sorted(r["ratio_official"] for r in res["runs"] if r["precision"] == prec)
                if not rs:
                    continue
                med = rs[len(rs) // 2] if len(rs) % 2 else (rs[len(rs) // 2 - 1] + rs[len(rs) // 2]) / 2
                res["median_ratio_official"][prec] = med
                print(f"median speedup official/timotion {med:.2f}x ({prec}; {len(rs)} rounds, each the official "
                      f"code then timotion: {', '.join(f'{r:.2f}' for r in rs)})")
    if a.json:
        print(json.dumps(res))


if __name__ == "__main__":
    main()
