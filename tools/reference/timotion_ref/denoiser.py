"""TIMotion (transformer / rwkv / mamba mixer, LPA or none) and InterGen denoisers.

Names match `decoder.net.*` of the official checkpoints. forward(x (B,T,524), t (B), cond (B,768),
mask (B,T) optional, taps dict optional) -> x0 prediction (B,T,524)."""
import torch
from torch import nn

from .layers import (AdaLN, ConvStack, CrossAttention, FFN, PositionalEncoding, SelfAttention,
                     TimestepEmbedder, interleave, split_pair)
from .mamba import MambaMixer
from .rwkv import ChannelMix, TimeMix

FEATS = 262
TEXT_DIM = 768


class FinalLayer(nn.Module):
    def __init__(self, dim, out):
        super().__init__()
        self.linear = nn.Linear(dim, out)

    def forward(self, x):
        return self.linear(x)


class TIMotionBlock(nn.Module):
    """One block on the interleaved sequence X (B, 2T, 2C); mixer in {transformer, rwkv, mamba}."""

    def __init__(self, C, heads, ff, mixer, lpa_first_norms, shift=1, bidirectional=True):
        super().__init__()
        D = 2 * C
        self.mixer_kind, self.C = mixer, C
        if mixer == "transformer":
            self.sa_block = SelfAttention(D, heads, C)
            self.ffn = FFN(D, ff, C)
        elif mixer == "rwkv":
            self.att_norm = AdaLN(D, C)
            self.att = TimeMix(D, shift, bidirectional)
            self.ffn_norm = AdaLN(D, C)
            self.ffn = ChannelMix(D, ff, shift)
        elif mixer == "mamba":
            self.mix_norm = AdaLN(D, C)
            self.mixer = MambaMixer(D, bidirectional)
            self.ffn = FFN(D, ff, C)
        else:
            raise ValueError(f"unknown mixer {mixer}")
        self.lpa = lpa_first_norms is not None
        if self.lpa:
            self.linear = nn.Linear(2 * C, C)
            self.conv = ConvStack(C, lpa_first_norms)

    def mix(self, X, emb, kpm, taps=None):
        if self.mixer_kind == "rwkv":
            self.att.taps = taps
        if self.mixer_kind == "mamba":
            self.mixer.taps = taps
        try:
            return self._mix(X, emb, kpm)
        finally:
            if self.mixer_kind == "rwkv":
                self.att.taps = None
            if self.mixer_kind == "mamba":
                self.mixer.taps = None

    def _mix(self, X, emb, kpm):
        if self.mixer_kind == "transformer":
            return self.sa_block(X, emb, kpm)
        if self.mixer_kind == "rwkv":
            return self.att(self.att_norm(X, emb))
        return self.mixer(self.mix_norm(X, emb))

    def channel(self, Y, emb):
        if self.mixer_kind == "rwkv":
            return self.ffn(self.ffn_norm(Y, emb))
        return self.ffn(Y, emb)

    def forward(self, a, b, emb, mask=None, taps=None):
        C = self.C
        X = interleave(a, b)
        kpm = None
        if mask is not None:  # rows >= 2*valid_length masked
            kpm = ~(mask > 0.5).repeat_interleave(2, dim=1)
        h1 = X + self.mix(X, emb, kpm, taps)
        if taps is not None:
            taps["X"], taps["h1"] = X, h1
        if self.lpa:
            # global: g_a = s1[2j] + s2[2j+1], g_b = s2[2j] + s1[2j+1]  (s1 = h1[:C], s2 = h1[C:])
            g_a, g_b = split_pair(h1, C)
            # local: ResConv1D stack on the block's input (padded frames zeroed), shared weights
            if mask is not None:
                a, b = a * mask.unsqueeze(-1), b * mask.unsqueeze(-1)
            l_a, l_b = self.conv(a, emb), self.conv(b, emb)
            f_a = self.linear(torch.cat([g_a, l_a], -1))
            f_b = self.linear(torch.cat([g_b, l_b], -1))
            Y = interleave(f_a, f_b)
            if taps is not None:
                taps.update(lpa_g_a=g_a, lpa_g_b=g_b, lpa_l_a=l_a, lpa_l_b=l_b, lpa_f_a=f_a,
                            lpa_f_b=f_b, lpa_Y=Y)
        else:
            Y = h1
        out = Y + self.channel(Y, emb)
        if taps is not None:
            taps["out"] = out
        return split_pair(out, C)


class InterGenBlock(nn.Module):
    """h1 = x + SA(x); h2 = h1 + CA(h1, y); out = h2 + FFN(h2)."""

    def __init__(self, C, heads, ff):
        super().__init__()
        self.sa_block = SelfAttention(C, heads, C)
        self.ca_block = CrossAttention(C, heads, C)
        self.ffn = FFN(C, ff, C)

    def forward(self, x, y, emb, kpm=None):
        h1 = x + self.sa_block(x, emb, kpm)
        h2 = h1 + self.ca_block(h1, y, emb, kpm)
        return h2 + self.ffn(h2, emb)


class Denoiser(nn.Module):
    def __init__(self, arch, C, heads, ff, layers, mixer="transformer", lpa_first_norms=None,
                 shift=1, bidirectional=True):
        """lpa_first_norms: per block, a list (one per conv block) of whether it has norm1; None = no LPA."""
        super().__init__()
        self.arch, self.C = arch, C
        self.sequence_pos_encoder = PositionalEncoding(C)
        self.embed_timestep = TimestepEmbedder(C, self.sequence_pos_encoder)
        self.motion_embed = nn.Linear(FEATS, C)
        self.text_embed = nn.Linear(TEXT_DIM, C)
        if arch == "intergen":
            self.blocks = nn.ModuleList([InterGenBlock(C, heads, ff) for _ in range(layers)])
        else:
            self.blocks = nn.ModuleList([
                TIMotionBlock(C, heads, ff, mixer, None if lpa_first_norms is None else lpa_first_norms[i],
                              shift, bidirectional) for i in range(layers)])
        self.out = FinalLayer(C, FEATS)

    def forward(self, x, t, cond, mask=None, taps=None):
        # emb = time_embed(pe[t]) + text_embed(cond)
        emb = self.embed_timestep(t) + self.text_embed(cond)
        # a = motion_embed(x[..., :262]) + pe[:T], b likewise (shared weights)
        a = self.sequence_pos_encoder(self.motion_embed(x[..., :FEATS]))
        b = self.sequence_pos_encoder(self.motion_embed(x[..., FEATS:]))
        if taps is not None:
            taps.update(emb=emb, a_in=a, b_in=b)
        kpm = None if mask is None else ~(mask > 0.5)
        for i, blk in enumerate(self.blocks):
            if self.arch == "intergen":
                a, b = blk(a, b, emb, kpm), blk(b, a, emb, kpm)
            else:
                bt = {} if (taps is not None and i == 0) else None
                a, b = blk(a, b, emb, mask, bt)
                if bt:
                    taps.update({f"block0_{k}": v for k, v in bt.items()})
            if taps is not None:
                taps[f"block{i}_a"], taps[f"block{i}_b"] = a, b
        y = torch.cat([self.out(a), self.out(b)], dim=-1)
        if taps is not None:
            taps["output"] = y
        return y
