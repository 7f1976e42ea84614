"""Deterministic random weights for synthetic reference models (nothing trivially zero, activations
of order 1). Used by make_mixer_checkpoints.py and perf/compare_pytorch.py."""
import math

import torch


def _inv_softplus(y):
    return y + torch.log(-torch.expm1(-y))


@torch.no_grad()
def randomize(model, seed, used_ids=(), grid=1.0 / 256):
    """Every parameter from one seeded generator, in named_parameters() order. token_embedding
    rows are zero except `used_ids` (the full table would be 150 MB of noise). Every other
    parameter is rounded to a multiple of `grid` (as the shared goldens are): exact in float32
    and bf16, and it lets the checkpoint gzip ~5x."""
    g = torch.Generator().manual_seed(seed)
    N = lambda *s: torch.randn(*s, generator=g)  # noqa: E731
    U = lambda lo, hi, *s: lo + (hi - lo) * torch.rand(*s, generator=g)  # noqa: E731
    for name, p in model.named_parameters():
        leaf = name.rsplit(".", 1)[-1]
        s = p.shape
        if name == "token_embedding.weight":
            p.zero_()
            ids = sorted(set(int(i) for i in used_ids))
            if ids:
                p[ids] = 0.1 * N(len(ids), s[1])
        elif name == "positional_embedding":
            p.copy_(0.05 * N(*s))
        elif leaf.startswith("time_maa_") and len(s) == 3 and s[0] == 1:  # time_maa_{x,w,k,v,r,g}
            p.copy_(U(0, 1, *s))
        elif leaf == "time_maa_w1":
            p.copy_(N(*s) / math.sqrt(s[0]))
        elif leaf == "time_maa_w2":
            p.copy_(0.3 * N(*s) / math.sqrt(s[1]))
        elif leaf == "time_decay":
            p.copy_(U(-3, 0.5, *s))
        elif leaf == "time_decay_w1":
            p.copy_(N(*s) / math.sqrt(s[0]))
        elif leaf == "time_decay_w2":
            p.copy_(0.3 * N(*s) / math.sqrt(s[0]))
        elif leaf == "time_faaaa":
            p.copy_(0.5 * N(*s))
        elif leaf.startswith("spatial_mix_"):
            p.copy_(U(0, 1, *s))
        elif leaf in ("A_log", "A_b_log"):  # Mamba's S4D-real init, jittered
            p.copy_(torch.log(torch.arange(1, s[1] + 1, dtype=torch.float)).expand(*s) + 0.1 * N(*s))
        elif leaf in ("D", "D_b"):
            p.copy_(1 + 0.2 * N(*s))
        elif leaf == "bias" and ".dt_proj" in name:  # softplus(bias) = dt in [1e-3, 1e-1], log-uniform
            p.copy_(_inv_softplus(torch.exp(U(math.log(1e-3), math.log(1e-1), *s))))
        elif len(s) == 1 and (leaf == "weight"):  # LayerNorm / GroupNorm affine
            p.copy_(1 + 0.1 * N(*s))
        elif len(s) == 1:  # biases
            p.copy_(0.05 * N(*s))
        else:  # Linear (out, in), Conv1d (out, in/groups, k), MHA in_proj: fan-in scaled
            fan_in = math.prod(s[1:])
            # AdaLN and the text tower (which needs no variety) get half scale
            gain = 0.5 if (".emb_layers." in name or not name.startswith("decoder.")) else 1.0
            p.copy_(gain * N(*s) / math.sqrt(fan_in))
        if grid and name != "token_embedding.weight":
            p.copy_(torch.round(p / grid) * grid)
    return model


def denoiser_parameters(model):
    """Every decoder.net. parameter (the pe buffers are not parameters)."""
    return sum(p.numel() for n, p in model.named_parameters() if n.startswith("decoder.net."))
