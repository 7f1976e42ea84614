"""Cosine schedule (float64), ddimK respacing, DDIM with eta and CFG, in-betweening (Algorithm 1)."""
import math

import numpy as np
import torch

NUM_STEPS = 1000


def cosine_alphas_cumprod(n=NUM_STEPS):
    # abar(s) = cos((s + 0.008)/1.008 * pi/2)^2; beta_i = min(1 - abar((i+1)/n)/abar(i/n), 0.999)
    f = lambda s: math.cos((s + 0.008) / 1.008 * math.pi / 2) ** 2  # noqa: E731
    betas = np.array([min(1 - f((i + 1) / n) / f(i / n), 0.999) for i in range(n)], dtype=np.float64)
    return np.cumprod(1.0 - betas)


def ddim_timesteps(K, n=NUM_STEPS):
    """ddimK: stride = smallest s with len(range(0, n, s)) == K."""
    for s in range(1, n):
        if len(range(0, n, s)) == K:
            return list(range(0, n, s))
    raise ValueError(f"cannot create exactly {K} steps with an integer stride")


class Schedule:
    """The respaced process: abar kept at the chosen steps (betas rebuilt from them, as
    guided-diffusion's SpacedDiffusion does, then cumprod again in float64)."""

    def __init__(self, K=50):
        ac = cosine_alphas_cumprod()
        self.timestep_map = ddim_timesteps(K)
        betas, last = [], 1.0
        for i in self.timestep_map:
            betas.append(1 - ac[i] / last)
            last = ac[i]
        self.alphas_cumprod = np.cumprod(1.0 - np.array(betas, dtype=np.float64))
        self.alphas_cumprod_prev = np.append(1.0, self.alphas_cumprod[:-1])

    def __len__(self):
        return len(self.timestep_map)


def _f32(v, like):
    # float64 coefficient -> float32 scalar tensor (guided-diffusion's _extract_into_tensor casts)
    return torch.tensor(float(v), dtype=torch.float64).float().to(like.device)


def cfg_net(net, x, t, cond, scale):
    """s * net(x, t, cond) + (1 - s) * net(x, t, 0), as one batch of 2B (unconditional cond = zeros)."""
    B = x.shape[0]
    out = net(torch.cat([x, x]), torch.cat([t, t]), torch.cat([cond, torch.zeros_like(cond)]))
    return scale * out[:B] + (1 - scale) * out[B:]


@torch.no_grad()
def ddim_sample(net, noise, cond, K=50, cfg=3.5, eta=0.0, generator=None):
    """Returns the x0 prediction of the last step. net(x, t, cond) predicts x0; t on 0..999."""
    sch = Schedule(K)
    x = noise
    B = x.shape[0]
    x0 = None
    for k in reversed(range(len(sch))):
        t = torch.full((B,), sch.timestep_map[k], dtype=torch.long)
        x0 = cfg_net(net, x, t, cond, cfg)
        ab, abp = sch.alphas_cumprod[k], sch.alphas_cumprod_prev[k]
        # eps = (x/sqrt(abar) - x0) / sqrt(1/abar - 1)
        eps = (_f32(np.sqrt(1.0 / ab), x) * x - x0) / _f32(np.sqrt(1.0 / ab - 1), x)
        ab32, abp32 = _f32(ab, x), _f32(abp, x)
        # sigma = eta sqrt((1-abar')/(1-abar)) sqrt(1 - abar/abar')
        sigma = eta * torch.sqrt((1 - abp32) / (1 - ab32)) * torch.sqrt(1 - ab32 / abp32)
        # x <- x0 sqrt(abar') + sqrt(1 - abar' - sigma^2) eps + sigma z (no z at k = 0)
        x = x0 * torch.sqrt(abp32) + torch.sqrt(1 - abp32 - sigma ** 2) * eps
        if k > 0 and eta != 0.0:
            x = x + sigma * torch.randn(x.shape, generator=generator, dtype=x.dtype)
    return x0


@torch.no_grad()
def inbetween_sample(net, noise, cond, gt, ratio=0.1, K=50, cfg=3.5, generator=None):
    """Algorithm 1: after each x0 prediction overwrite frames [0, n) and [L-n, L), n = int(ratio*L),
    with the normalized ground truth gt (B, L, 524); then x <- sqrt(abar') x0 + sqrt(1-abar') eps,
    eps fresh N(0, 1) noise. Returns the last x0."""
    sch = Schedule(K)
    x = noise
    B, L = x.shape[:2]
    n = int(ratio * L)
    x0 = None
    for k in reversed(range(len(sch))):
        t = torch.full((B,), sch.timestep_map[k], dtype=torch.long)
        x0 = cfg_net(net, x, t, cond, cfg).clone()
        x0[:, :n] = gt[:, :n]
        x0[:, L - n:] = gt[:, L - n:]
        abp32 = _f32(sch.alphas_cumprod_prev[k], x)
        eps = torch.randn(x.shape, generator=generator, dtype=x.dtype)
        x = torch.sqrt(abp32) * x0 + torch.sqrt(1 - abp32) * eps
    return x0
