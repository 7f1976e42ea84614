"""RWKV mixer of mixers.md: RWKV-6 time mix (bidirectional WKV or causal) and channel mix."""
import torch
from torch import nn
import torch.nn.functional as F

HEAD_SIZE = 64
MAA_DIM = 32  # time_maa_w1: D -> 5 * 32
DECAY_DIM = 64


def token_shift(x, d, head_size=HEAD_SIZE):
    """shift(x)[n]: per head of `head_size` channels, the first half takes x[n-d], the second half
    x[n+d], zero outside 0..N-1.  x (B, N, D)."""
    B, N, D = x.shape
    xh = x.view(B, N, D // head_size, head_size)
    out = torch.zeros_like(xh)
    h = head_size // 2
    if d < N:
        out[:, d:, :, :h] = xh[:, : N - d, :, :h]
        out[:, : N - d, :, h:] = xh[:, d:, :, h:]
    return out.view(B, N, D)


def wkv(r, k, v, e, u, bidirectional):
    """Per head (64 key channels j, 64 value channels i), state S[j, i]; all (B, H, N, 64), u (H, 64).
    backward: y_n = r_n S; S = e_n * S + k_n v_n^T   (n = N-1 .. 0)
    forward:  y_n += r_n (u * k_n v_n^T + S); S = e_n * S + k_n v_n^T   (n = 0 .. N-1)"""
    B, H, N, K = r.shape
    y = torch.zeros_like(v)
    if bidirectional:
        S = r.new_zeros(B, H, K, K)
        for n in range(N - 1, -1, -1):
            y[:, :, n] = torch.einsum("bhj,bhji->bhi", r[:, :, n], S)
            S = e[:, :, n].unsqueeze(-1) * S + k[:, :, n].unsqueeze(-1) * v[:, :, n].unsqueeze(-2)
    S = r.new_zeros(B, H, K, K)
    for n in range(N):
        kv = k[:, :, n].unsqueeze(-1) * v[:, :, n].unsqueeze(-2)
        y[:, :, n] += torch.einsum("bhj,bhji->bhi", r[:, :, n], u.unsqueeze(-1) * kv + S)
        S = e[:, :, n].unsqueeze(-1) * S + kv
    return y


class TimeMix(nn.Module):
    def __init__(self, D, shift=1, bidirectional=True):
        super().__init__()
        H = D // HEAD_SIZE
        for n in "xwkvrg":
            setattr(self, f"time_maa_{n}", nn.Parameter(torch.zeros(1, 1, D)))
        self.time_maa_w1 = nn.Parameter(torch.zeros(D, 5 * MAA_DIM))
        self.time_maa_w2 = nn.Parameter(torch.zeros(5, MAA_DIM, D))
        self.time_decay = nn.Parameter(torch.zeros(1, 1, D))
        self.time_decay_w1 = nn.Parameter(torch.zeros(D, DECAY_DIM))
        self.time_decay_w2 = nn.Parameter(torch.zeros(DECAY_DIM, D))
        self.time_faaaa = nn.Parameter(torch.zeros(H, HEAD_SIZE))
        self.receptance = nn.Linear(D, D, bias=False)
        self.key = nn.Linear(D, D, bias=False)
        self.value = nn.Linear(D, D, bias=False)
        self.gate = nn.Linear(D, D, bias=False)
        self.output = nn.Linear(D, D, bias=False)
        self.ln_x = nn.GroupNorm(H, D, eps=1e-5)
        self.H, self.shift, self.bidirectional = H, shift, bidirectional
        self.taps = None  # a dict to receive the intermediates (dump.py), or None

    def forward(self, x):
        B, N, D = x.shape
        # xx = shift(x) - x; xxx = x + xx*maa_x; m = tanh(xxx @ maa_w1) as 5 x 32; m_i @ maa_w2[i]
        xx = token_shift(x, self.shift) - x
        xxx = x + xx * self.time_maa_x
        m = torch.tanh(xxx @ self.time_maa_w1).view(B * N, 5, MAA_DIM).transpose(0, 1)
        mw, mk, mv, mr, mg = torch.bmm(m, self.time_maa_w2).view(5, B, N, D).unbind(0)
        xw = x + xx * (self.time_maa_w + mw)
        xk = x + xx * (self.time_maa_k + mk)
        xv = x + xx * (self.time_maa_v + mv)
        xr = x + xx * (self.time_maa_r + mr)
        xg = x + xx * (self.time_maa_g + mg)
        r, k, v = self.receptance(xr), self.key(xk), self.value(xv)
        g = F.silu(self.gate(xg))
        # w = time_decay + tanh(xw @ decay_w1) @ decay_w2; e = exp(-exp(w))
        w = self.time_decay + torch.tanh(xw @ self.time_decay_w1) @ self.time_decay_w2
        e = torch.exp(-torch.exp(w))

        def heads(t):
            return t.view(B, N, self.H, HEAD_SIZE).transpose(1, 2)

        y = wkv(heads(r), heads(k), heads(v), heads(e), self.time_faaaa, self.bidirectional)
        y = y.transpose(1, 2).reshape(B * N, D)
        if self.taps is not None:
            self.taps.update(rwkv_xx=xx, rwkv_r=r, rwkv_k=k, rwkv_v=v, rwkv_g=g, rwkv_w=w, rwkv_wkv=y.view(B, N, D))
        # GroupNorm(H groups) of each token's D channels (each head's 64 normalized alone), affine ln_x
        y = self.ln_x(y).view(B, N, D)
        return self.output(y * g)


class ChannelMix(nn.Module):
    """xx = shift(x); xk = x*mix_k + xx*(1-mix_k); xr likewise;
    sigmoid(receptance(xr)) * value(relu(key(xk))^2)."""

    def __init__(self, D, ff, shift=1):
        super().__init__()
        self.spatial_mix_k = nn.Parameter(torch.zeros(1, 1, D))
        self.spatial_mix_r = nn.Parameter(torch.zeros(1, 1, D))
        self.key = nn.Linear(D, ff, bias=False)
        self.receptance = nn.Linear(D, D, bias=False)
        self.value = nn.Linear(ff, D, bias=False)
        self.shift = shift

    def forward(self, x):
        xx = token_shift(x, self.shift)
        xk = x * self.spatial_mix_k + xx * (1 - self.spatial_mix_k)
        xr = x * self.spatial_mix_r + xx * (1 - self.spatial_mix_r)
        k = torch.square(torch.relu(self.key(xk)))
        return torch.sigmoid(self.receptance(xr)) * self.value(k)
