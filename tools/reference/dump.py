#!/usr/bin/env python3
"""Saves the intermediate activations of one conditional denoiser call on a golden folder's
x_t / t / cond, and of the text encoder on its tokens.npy, as float32 .npy files in --out.

usage: /usr/bin/python3 tools/reference/dump.py --ckpt X.ckpt[.gz] --golden DIR --out DIR
       [--heads H] [--shift D] [--direction bi|causal]   (defaults from DIR/meta.json)

Files (B = batch, T = frames, C = latent, N = 2T, D = 2C):
  text_embed (B,77,768)         token_embedding[ids] + positional_embedding
  text_clip_block{i} (B,77,768) after each CLIP residual block
  text_ln_final, text_encoder_layer{i}, text_clip_ln (B,77,768); cond (B,768)
  emb (B,C); a_in, b_in (B,T,C) motion_embed + pe
  block0_X (B,N,D) interleaved input of block 0; block0_h1 (B,N,D) X + mixer(AdaLN(X))
  block0_lpa_{g_a,g_b,l_a,l_b,f_a,f_b} (B,T,C), block0_lpa_Y (B,N,D)   (LPA models)
  block0_out (B,N,D) Y + FFN(AdaLN(Y)); block{i}_a, block{i}_b (B,T,C) after each block
  output (B,T,524) the x0 prediction (== denoise_cond.npy)
  RWKV block 0 time mix: block0_rwkv_{xx,r,k,v,g,w,wkv} (B,N,D): shift(x)-x, r, k, v, silu(gate),
    w (before exp(-exp)), WKV output before GroupNorm.  (x = AdaLN_att(X))
  Mamba block 0 mixer: block0_mamba_{u,z} (B,N,2D) in_proj halves; block0_mamba_{conv,delta,B,C,scan}
    forward branch: silu(conv(u)), softplus(dt_proj), Bm, Cm, scan incl. D*u' (before silu(z) gate);
    block0_mamba_b_* the same for the backward branch IN ITS REVERSED ORDER; block0_mamba_y_f,
    block0_mamba_y_b (B,N,2D) the gated branch outputs (y_b reversed back).
InterGen has no block0_X/h1/lpa (no interleaving)."""
import argparse
import json
import os
import sys

import numpy as np
import torch

sys.path.insert(0, os.path.dirname(os.path.abspath(__file__)))
import timotion_ref as ref  # noqa: E402


def main():
    ap = argparse.ArgumentParser(description=__doc__, formatter_class=argparse.RawDescriptionHelpFormatter)
    ap.add_argument("--ckpt", required=True)
    ap.add_argument("--golden", required=True, help="folder with tokens.npy, x_t.npy, t.npy, cond.npy")
    ap.add_argument("--out", required=True)
    ap.add_argument("--heads", type=int)
    ap.add_argument("--shift", type=int)
    ap.add_argument("--direction", choices=["bi", "causal"])
    a = ap.parse_args()
    mp = os.path.join(a.golden, "meta.json")
    meta = json.load(open(mp)) if os.path.exists(mp) else {}
    heads = a.heads or meta.get("heads")
    model = ref.load(a.ckpt, heads=heads, shift=a.shift or meta.get("shift", 1),
                     direction=a.direction or meta.get("direction", "bi"))
    g = lambda n: np.load(os.path.join(a.golden, n))  # noqa: E731
    taps = {}
    with torch.no_grad():
        model.encode_text(torch.from_numpy(g("tokens.npy").astype(np.int64)), taps)
        model.denoise(torch.from_numpy(g("x_t.npy")), torch.from_numpy(g("t.npy").astype(np.int64)),
                      torch.from_numpy(g("cond.npy")), taps=taps)
    os.makedirs(a.out, exist_ok=True)
    for name, v in taps.items():
        arr = v.detach().float().contiguous().numpy()
        np.save(os.path.join(a.out, name + ".npy"), arr)
        print(f"{name}.npy {list(arr.shape)}")
    print(f"wrote {len(taps)} arrays to {a.out}")


if __name__ == "__main__":
    main()
