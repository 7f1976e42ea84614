#!/usr/bin/env python3
"""Times one sample of the official code itself: the released TIMotion (AIGC-Explorer/TIMotion)
or InterGen (tr3e/InterGen) repository's own diffusion module and sampling loop (its
`forward`, DDIM with classifier-free guidance), at the released sizes with random weights, on
the CPU. This is the baseline users would run instead; it is what perf/compare_pytorch.py
--official runs, in the same session as the engine.

usage: /usr/bin/python3 perf/time_official.py --official DIR --model transformer|intergen
       [--frames 210] [--steps 50] [--cfg 3.5] [--threads 2] [--seed 0] [--json]

DIR is a checkout of the official repository (its data/ folder included: the official code loads
./data/global_mean.npy at import), for example
  git clone https://github.com/AIGC-Explorer/TIMotion DIR
Nothing of it is copied into this project: it is imported from DIR at run time.

What is timed: the official `TIMotionDiffusion.forward` / `InterDiffusion.forward` (the
sampling loop, 2 network calls per step with CFG), the same span `timotion generate` reports
as "... in X s". The text encoder (CLIP, once per sample) is not built: the official module
that wraps it imports the `clip` package, which Debian does not ship, so a placeholder stands in
for that import (it is never called). OPENBLAS_CORETYPE and OPENBLAS_L2_SIZE are removed from
the environment, as for the recorded baseline (../shared/perf/baseline.md). Weights: PyTorch's default initialisation, seeded; the
official zero-initialised output layer gets small random weights so the sample is not all
zeros (the cost is the same).

Needs python3-torch, python3-numpy, python3-scipy, python3-matplotlib, python3-pil and
python3-tqdm (the official modules import them): tools/install-deps.sh --perf."""
import argparse
import json
import os
import sys
import time
import types

# The released sizes (official-models.md; the paper's TIMotion with LPA, InterGen's config).
SIZES = {
    "transformer": dict(NAME="TIMotion", NUM_LAYERS=5, NUM_HEADS=16, LATENT_DIM=512, FF_SIZE=2048,
                        LPA=True, conv_layers=1, dilation_rate=1, norm="AdaLN"),
    "intergen": dict(NAME="InterGen", NUM_LAYERS=8, NUM_HEADS=8, LATENT_DIM=1024, FF_SIZE=2048),
}
OPENBLAS_VARS = ["OPENBLAS_CORETYPE", "OPENBLAS_L2_SIZE"]
COMMON = dict(DROPOUT=0.1, INPUT_DIM=262, ACTIVATION="gelu", DIFFUSION_STEPS=1000, BETA_SCHEDULER="cosine",
              SAMPLER="uniform", MOTION_REP="global", FINETUNE=False, T_BAR=700, CONTROL="text", CFG_WEIGHT=3.5)


class Cfg(dict):
    """The attribute-style config the official code reads (yacs' CfgNode in the original)."""
    __getattr__ = dict.__getitem__


def import_official(root, model):
    if not os.path.isfile(os.path.join(root, "models", "nets.py")):
        sys.exit(f"time_official: {root} is not a checkout of the official repository (no models/nets.py)")
    # `clip` (OpenAI's package) is imported at module level by the text-encoder wrapper only.
    if "clip" not in sys.modules:
        sys.modules["clip"] = types.ModuleType("clip")
    # The official code reads ./data/global_mean.npy (and others) relative to its own root.
    os.chdir(root)
    sys.path.insert(0, root)
    import models.nets as nets  # the official module
    cls = "TIMotionDiffusion" if model == "transformer" else "InterDiffusion"
    if not hasattr(nets, cls):
        sys.exit(f"time_official: {root}/models/nets.py has no {cls}: is it the {model} repository?")
    return getattr(nets, cls)


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--official", required=True, help="checkout of the official repository")
    ap.add_argument("--model", choices=sorted(SIZES), default="transformer")
    ap.add_argument("--frames", type=int, default=210)
    ap.add_argument("--steps", type=int, default=50, help="ddimK")
    ap.add_argument("--cfg", type=float, default=3.5)
    ap.add_argument("--threads", type=int, default=2)
    ap.add_argument("--seed", type=int, default=0)
    ap.add_argument("--json", action="store_true")
    a = ap.parse_args()
    if any(v in os.environ for v in OPENBLAS_VARS):
        # the baseline (and what a user gets by default) has OpenBLAS pick its kernels by CPUID
        env = {k: v for k, v in os.environ.items() if k not in OPENBLAS_VARS}
        os.execve(sys.executable, [sys.executable] + sys.argv, env)
    if not 1 <= a.frames <= 1000 or not 1 <= a.steps <= 1000 or a.threads < 1:
        ap.error("--frames and --steps must be 1 to 1000, --threads at least 1")
    import torch
    Diffusion = import_official(os.path.abspath(a.official), a.model)
    torch.set_num_threads(a.threads)
    torch.manual_seed(a.seed)
    cfg = Cfg(COMMON, **SIZES[a.model], CFG_WEIGHT=a.cfg, STRATEGY=f"ddim{a.steps}")
    decoder = Diffusion(cfg, sampling_strategy=cfg.STRATEGY).eval()
    with torch.no_grad():
        for p in decoder.net.out.parameters():
            p.normal_(0.0, 0.002)
    params = sum(p.numel() for p in decoder.net.parameters())
    g = torch.Generator().manual_seed(a.seed + 1)
    batch = {"cond": torch.randn(1, 768, generator=g), "motion_lens": torch.tensor([a.frames])}
    t0, c0 = time.time(), time.process_time()
    out = decoder(batch)["output"]
    sec, cpu = time.time() - t0, time.process_time() - c0
    if not torch.isfinite(out).all():
        sys.exit("time_official: the sample is not finite")
    res = dict(model=a.model, frames=a.frames, steps=a.steps, cfg=a.cfg, threads=a.threads,
               params_denoiser=params, seconds_official=sec, cpu_seconds_official=cpu,
               torch=torch.__version__, load_average=os.getloadavg()[0])
    print(f"official {a.model}: {sec:.2f} s per sample, {cpu:.2f} s CPU ({params / 1e6:.2f} M denoiser parameters, "
          f"T {a.frames}, ddim{a.steps}, CFG {a.cfg}, {a.threads} threads, torch {torch.__version__}, "
          f"load average {res['load_average']:.1f})", file=sys.stderr if a.json else sys.stdout)
    if a.json:
        print(json.dumps(res))


if __name__ == "__main__":
    main()
