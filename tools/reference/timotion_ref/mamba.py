"""Mamba mixer of mixers.md: Mamba-1 selective scan, bidirectional (Vision Mamba v2) or causal."""
import math

import torch
from torch import nn
import torch.nn.functional as F

D_STATE = 16
D_CONV = 4


def selective_scan(u, delta, A, Bm, Cm, Dskip):
    """u, delta (B, L, d); A (d, n); Bm, Cm (B, L, n); Dskip (d).
    h_l = exp(delta_l A) * h_{l-1} + (delta_l u_l) Bm_l^T;  y_l = h_l Cm_l + D * u_l."""
    Bsz, L, d = u.shape
    dA = torch.exp(delta.unsqueeze(-1) * A)  # (B, L, d, n)
    dBu = (delta * u).unsqueeze(-1) * Bm.unsqueeze(2)  # (B, L, d, n)
    h = u.new_zeros(Bsz, d, A.shape[1])
    ys = []
    for l in range(L):
        h = dA[:, l] * h + dBu[:, l]
        ys.append(torch.einsum("bdn,bn->bd", h, Cm[:, l]))
    return torch.stack(ys, dim=1) + u * Dskip


class MambaMixer(nn.Module):
    def __init__(self, D, bidirectional=True):
        super().__init__()
        di = 2 * D
        R = math.ceil(D / 16)
        self.d_inner, self.dt_rank, self.bidirectional = di, R, bidirectional
        self.taps = None  # a dict to receive the intermediates (dump.py), or None
        self.in_proj = nn.Linear(D, 2 * di, bias=False)
        self.out_proj = nn.Linear(di, D, bias=False)
        for sfx in ["", "_b"] if bidirectional else [""]:
            setattr(self, "conv1d" + sfx, nn.Conv1d(di, di, D_CONV, groups=di, padding=D_CONV - 1))
            setattr(self, "x_proj" + sfx, nn.Linear(di, R + 2 * D_STATE, bias=False))
            setattr(self, "dt_proj" + sfx, nn.Linear(R, di))
            setattr(self, "A_b_log" if sfx else "A_log", nn.Parameter(torch.zeros(di, D_STATE)))
            setattr(self, "D" + sfx, nn.Parameter(torch.ones(di)))

    def branch(self, u, z, sfx):
        """u' = silu(causal depthwise conv(u)); [dt, Bm, Cm] = x_proj(u'); delta = softplus(dt_proj(dt));
        y = scan(u', delta, -exp(A_log), Bm, Cm) + D u'; y * silu(z).  u, z (B, L, d_inner)."""
        L = u.shape[1]
        conv = getattr(self, "conv1d" + sfx)
        u = F.silu(conv(u.transpose(1, 2))[..., :L].transpose(1, 2))
        dt, Bm, Cm = getattr(self, "x_proj" + sfx)(u).split([self.dt_rank, D_STATE, D_STATE], dim=-1)
        delta = F.softplus(getattr(self, "dt_proj" + sfx)(dt))
        A = -torch.exp(getattr(self, "A_b_log" if sfx else "A_log"))
        y = selective_scan(u, delta, A, Bm, Cm, getattr(self, "D" + sfx))
        if self.taps is not None:  # in the branch's own (for _b: reversed) order
            self.taps.update({f"mamba{sfx}_conv": u, f"mamba{sfx}_delta": delta, f"mamba{sfx}_B": Bm,
                              f"mamba{sfx}_C": Cm, f"mamba{sfx}_scan": y})
        return y * F.silu(z)

    def forward(self, x):  # x (B, N, D)
        u, z = self.in_proj(x).chunk(2, dim=-1)
        if self.taps is not None:
            self.taps.update(mamba_u=u, mamba_z=z)
        y = self.branch(u, z, "")
        if self.taps is not None:
            self.taps["mamba_y_f"] = y
        if self.bidirectional:
            # backward branch: the whole [u, z] reversed in n, `_b` weights, reversed back; (y_f + y_b)/2
            yb = self.branch(u.flip(1), z.flip(1), "_b").flip(1)
            if self.taps is not None:
                self.taps["mamba_y_b"] = yb
            y = (y + yb) / 2
        return self.out_proj(y)
