#!/usr/bin/env python3
"""Builds small random RWKV / Mamba models with this project's reference, for the configurations
the shared rwkv/ and mamba/ goldens do not cover, and saves each in the golden folder layout:
  <out>/<name>/<name>.ckpt.gz (official Lightning layout, gzip), meta.json, tokens.npy, cond.npy,
  x_t.npy, t.npy, denoise_cond.npy, denoise_cfg.npy, noise.npy, sample.npy.
Deterministic (fixed seeds, CPU torch). A folder whose meta.json records the same generator hash
is left as it is (use --force to rebuild).

usage: /usr/bin/python3 tools/reference/make_mixer_checkpoints.py --out DIR [--vocab bpe.txt.gz]
       [--only NAME ...] [--force]"""
import argparse
import fcntl
import hashlib
import json
import os
import sys
import time

import numpy as np
import torch

HERE = os.path.dirname(os.path.abspath(__file__))
sys.path.insert(0, HERE)
import timotion_ref as ref  # noqa: E402
from timotion_ref.tokenizer import Tokenizer  # noqa: E402

PROMPTS = ["two people dance a slow waltz together",
           "one person kicks and the other dodges to the left!"]
BASE = dict(arch="timotion", latent=64, layers=2, clip_layers=1, cfg=3.5, steps="ddim50")
VARIANTS = {
    "rwkv-causal": dict(mixer="rwkv", direction="causal", shift=1, lpa=1, ff=256, frames=25, seed=41),
    "rwkv-shift2": dict(mixer="rwkv", direction="bi", shift=2, lpa=1, ff=256, frames=23, seed=42),
    "rwkv-nolpa": dict(mixer="rwkv", direction="bi", shift=1, lpa=0, ff=256, frames=21, seed=43),
    "mamba-causal": dict(mixer="mamba", direction="causal", shift=1, lpa=1, ff=192, frames=22, seed=44),
    "mamba-nolpa": dict(mixer="mamba", direction="bi", shift=1, lpa=0, ff=192, frames=27, seed=45),
}


def default_vocab():
    shared = os.environ.get("TIMOTION_SHARED") or os.path.join(HERE, "..", "..", "..", "shared")
    return os.path.join(shared, "data", "clip", "bpe_simple_vocab_16e6.txt.gz")


def generator_hash():
    h = hashlib.sha256()
    srcs = [os.path.abspath(__file__)] + sorted(
        os.path.join(HERE, "timotion_ref", f) for f in os.listdir(os.path.join(HERE, "timotion_ref"))
        if f.endswith(".py"))
    for p in srcs:
        h.update(open(p, "rb").read())
    return h.hexdigest()[:16]


@torch.no_grad()
def make(name, spec, tok, out_root, ghash):
    meta = dict(BASE, **spec)
    d = os.path.join(out_root, name)
    os.makedirs(d, exist_ok=True)
    C, L = meta["latent"], meta["layers"]
    cfg = dict(arch="timotion", mixer=meta["mixer"], latent=C, heads=2 * C // 64 if meta["mixer"] == "rwkv" else 1,
               ff=meta["ff"], layers=L, clip_layers=meta["clip_layers"],
               lpa_first_norms=[[i > 0] for i in range(L)] if meta["lpa"] else None,
               shift=meta["shift"], direction=meta["direction"])
    model = ref.build(cfg)
    tokens = np.array([tok.context(p) for p in PROMPTS], dtype=np.int32)
    ref.randomize(model, meta["seed"], used_ids=np.unique(tokens))
    g = torch.Generator().manual_seed(1000 + meta["seed"])
    B, T = len(PROMPTS), meta["frames"]
    x_t = torch.randn(B, T, 524, generator=g)
    t = torch.randint(0, 1000, (B,), generator=g)
    noise = torch.randn(B, T, 524, generator=g)
    net = model.decoder.net
    cond = model.encode_text(torch.from_numpy(tokens.astype(np.int64)))
    files = dict(tokens=tokens, cond=cond, x_t=x_t, t=t.to(torch.int32), denoise_cond=net(x_t, t, cond),
                 denoise_cfg=ref.cfg_net(net, x_t, t, cond, meta["cfg"]),
                 noise=noise, sample=ref.ddim_sample(net, noise, cond, K=50, cfg=meta["cfg"]))
    for k, v in files.items():
        np.save(os.path.join(d, k + ".npy"), v.numpy() if torch.is_tensor(v) else v)
    ckpt = os.path.join(d, f"{name}.ckpt.gz")
    ref.save_lightning(model, ckpt)
    meta.update(prompts=PROMPTS, params_denoiser=ref.denoiser_parameters(model),
                timestep_map=ref.Schedule(50).timestep_map, generator=ghash,
                made_by="tools/reference/make_mixer_checkpoints.py")
    with open(os.path.join(d, "meta.json.part"), "w") as f:
        json.dump(meta, f, indent=1)
    os.replace(os.path.join(d, "meta.json.part"), os.path.join(d, "meta.json"))  # last: marks it complete
    return os.path.getsize(ckpt)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--out", required=True)
    ap.add_argument("--vocab", default=default_vocab())
    ap.add_argument("--only", nargs="*", choices=sorted(VARIANTS))
    ap.add_argument("--force", action="store_true")
    a = ap.parse_args()
    if not os.path.exists(a.vocab):
        print(f"make_mixer_checkpoints: vocabulary {a.vocab} not found (pass --vocab)", file=sys.stderr)
        return 1
    torch.set_num_threads(max(1, min(2, os.cpu_count() or 1)))
    tok = Tokenizer(a.vocab)
    ghash = generator_hash()
    os.makedirs(a.out, exist_ok=True)
    for name in a.only or VARIANTS:
        # one generator per folder at a time (ctest runs tests in parallel)
        with open(os.path.join(a.out, f".{name}.lock"), "w") as lock:
            fcntl.flock(lock, fcntl.LOCK_EX)
            mp = os.path.join(a.out, name, "meta.json")
            if not a.force and os.path.exists(mp) and json.load(open(mp)).get("generator") == ghash:
                print(f"{name}: up to date")
                continue
            if os.path.exists(mp):
                os.remove(mp)
            t0 = time.time()
            size = make(name, VARIANTS[name], tok, a.out, ghash)
            print(f"{name}: {size / 1e6:.1f} MB ckpt.gz, {time.time() - t0:.1f}s")
    return 0


if __name__ == "__main__":
    sys.exit(main())
