"""Building blocks shared by the TIMotion and InterGen denoisers (official-models.md)."""
import math

import torch
from torch import nn
import torch.nn.functional as F


def sinusoid_table(length, dim):
    # pe[p, 2i] = sin(p d_i), pe[p, 2i+1] = cos(p d_i), d_i = exp(2i * (-ln 10000 / C))
    pe = torch.zeros(length, dim)
    pos = torch.arange(0, length, dtype=torch.float).unsqueeze(1)
    div = torch.exp(torch.arange(0, dim, 2).float() * (-math.log(10000.0) / dim))
    pe[:, 0::2] = torch.sin(pos * div)
    pe[:, 1::2] = torch.cos(pos * div)
    return pe


class PositionalEncoding(nn.Module):
    def __init__(self, dim, max_len=5000):
        super().__init__()
        self.register_buffer("pe", sinusoid_table(max_len, dim))

    def forward(self, x):  # x (B, T, C): x + pe[:T]
        return x + self.pe[: x.shape[1]].unsqueeze(0)


class TimestepEmbedder(nn.Module):
    """time_embed(pe[t]): Linear(C,C) -> SiLU -> Linear(C,C)."""

    def __init__(self, dim, pos_encoder):
        super().__init__()
        self.sequence_pos_encoder = pos_encoder
        self.time_embed = nn.Sequential(nn.Linear(dim, dim), nn.SiLU(), nn.Linear(dim, dim))

    def forward(self, t):
        return self.time_embed(self.sequence_pos_encoder.pe[t.long()])


class AdaLN(nn.Module):
    """[scale, shift] = Linear(SiLU(emb)); LayerNorm(h, no affine, eps 1e-6) * (1 + scale) + shift."""

    def __init__(self, dim, emb_dim):
        super().__init__()
        self.emb_layers = nn.Sequential(nn.SiLU(), nn.Linear(emb_dim, 2 * dim))
        self.dim = dim

    def forward(self, h, emb):  # h (B, N, dim), emb (B, emb_dim)
        scale, shift = self.emb_layers(emb).unsqueeze(1).chunk(2, dim=-1)
        return F.layer_norm(h, (self.dim,), eps=1e-6) * (1 + scale) + shift


class FFN(nn.Module):
    """FFN(AdaLN(x)): linear1 (dim->ff) -> exact GELU -> linear2 (ff->dim). Returns the branch only."""

    def __init__(self, dim, ff, emb_dim):
        super().__init__()
        self.norm = AdaLN(dim, emb_dim)
        self.linear1 = nn.Linear(dim, ff)
        self.linear2 = nn.Linear(ff, dim)

    def forward(self, x, emb):
        return self.linear2(F.gelu(self.linear1(self.norm(x, emb))))


class SelfAttention(nn.Module):
    """MHA(AdaLN(x)) with add_zero_attn=True (one zero key/value appended after the projections)."""

    def __init__(self, dim, heads, emb_dim):
        super().__init__()
        self.norm = AdaLN(dim, emb_dim)
        self.attention = nn.MultiheadAttention(dim, heads, batch_first=True, add_zero_attn=True)

    def forward(self, x, emb, key_padding_mask=None):
        h = self.norm(x, emb)
        return self.attention(h, h, h, key_padding_mask=key_padding_mask, need_weights=False)[0]


class CrossAttention(nn.Module):
    """MHA(AdaLN(x), AdaLN_xf(y)): queries from x, keys/values from y, add_zero_attn=True."""

    def __init__(self, dim, heads, emb_dim):
        super().__init__()
        self.norm = AdaLN(dim, emb_dim)
        self.xf_norm = AdaLN(dim, emb_dim)
        self.attention = nn.MultiheadAttention(dim, heads, batch_first=True, add_zero_attn=True)

    def forward(self, x, y, emb, key_padding_mask=None):
        q = self.norm(x, emb)
        kv = self.xf_norm(y, emb)
        return self.attention(q, kv, kv, key_padding_mask=key_padding_mask, need_weights=False)[0]


class ResConvBlock(nn.Module):
    """LPA local branch: [AdaLN + SiLU] -> Conv1d k3 p1 -> AdaLN + SiLU -> Conv1d k1 -> + input.

    The first AdaLN exists only when `first_norm` (absent in block 0 of the release)."""

    def __init__(self, dim, first_norm):
        super().__init__()
        if first_norm:
            self.norm1 = AdaLN(dim, dim)
        self.conv1 = nn.Conv1d(dim, dim, 3, padding=1)
        self.norm2 = AdaLN(dim, dim)
        self.conv2 = nn.Conv1d(dim, dim, 1)
        self.first_norm = first_norm

    def forward(self, x, emb):  # x (B, T, C)
        h = F.silu(self.norm1(x, emb)) if self.first_norm else x
        h = self.conv1(h.transpose(1, 2)).transpose(1, 2)
        h = F.silu(self.norm2(h, emb))
        h = self.conv2(h.transpose(1, 2)).transpose(1, 2)
        return h + x


class ConvStack(nn.Module):
    def __init__(self, dim, first_norms):
        super().__init__()
        self.blocks = nn.ModuleList([ResConvBlock(dim, f) for f in first_norms])

    def forward(self, x, emb):
        for b in self.blocks:
            x = b(x, emb)
        return x


def interleave(a, b):
    """(B,T,C),(B,T,C) -> X (B,2T,2C): row 2j = [a_j | b_j], row 2j+1 = [b_j | a_j]."""
    B, T, C = a.shape
    return torch.stack([torch.cat([a, b], -1), torch.cat([b, a], -1)], dim=2).reshape(B, 2 * T, 2 * C)


def split_pair(out, C):
    """a' = out[2j,:C] + out[2j+1,C:], b' = out[2j,C:] + out[2j+1,:C]."""
    ev, od = out[:, 0::2], out[:, 1::2]
    return ev[..., :C] + od[..., C:], ev[..., C:] + od[..., :C]
