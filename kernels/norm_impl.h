// Normalisations templated on the xsimd architecture: rows [r0, r1) of the matrix.
#pragma once
#include <cmath>
#include "kernels/simd.h"

#include "kernels/act_simd.h"

namespace tmo::k::detail {

// Two-pass statistics of x[0..n): mean = sum x / n, var = sum (x - mean)^2 / n (biased, as
// PyTorch), float32 lanes then a horizontal sum. Returns {mean, 1/sqrt(var + eps)}.
template <class A>
inline void row_stats(const float* x, int64_t n, float eps, float& mean, float& rstd) {
  using B = xsimd::batch<float, A>;
  constexpr int64_t W = B::size;
  B s0(0.f), s1(0.f);
  int64_t i = 0;
  for (; i + 2 * W <= n; i += 2 * W) {
    s0 += B::load_unaligned(x + i);
    s1 += B::load_unaligned(x + i + W);
  }
  for (; i + W <= n; i += W) s0 += B::load_unaligned(x + i);
  float s = xsimd::hadd(s0 + s1);
  for (; i < n; ++i) s += x[i];
  mean = s / float(n);
  const B m(mean);
  B q0(0.f), q1(0.f);
  for (i = 0; i + 2 * W <= n; i += 2 * W) {
    B d0 = B::load_unaligned(x + i) - m, d1 = B::load_unaligned(x + i + W) - m;
    q0 = simd::vfma(d0, d0, q0);
    q1 = simd::vfma(d1, d1, q1);
  }
  for (; i + W <= n; i += W) {
    B d = B::load_unaligned(x + i) - m;
    q0 = simd::vfma(d, d, q0);
  }
  float q = xsimd::hadd(q0 + q1);
  for (; i < n; ++i) q += (x[i] - mean) * (x[i] - mean);
  rstd = 1.f / std::sqrt(q / float(n) + eps);
}

// y = (x - mean) * rstd * gamma + beta   (gamma / beta may be null)
template <class A>
inline void norm_affine(const float* x, float* y, int64_t n, float mean, float rstd,
                        const float* gamma, const float* beta) {
  using B = xsimd::batch<float, A>;
  constexpr int64_t W = B::size;
  const B m(mean), r(rstd);
  int64_t i = 0;
  for (; i + W <= n; i += W) {
    B v = (B::load_unaligned(x + i) - m) * r;
    if (gamma) v *= B::load_unaligned(gamma + i);
    if (beta) v += B::load_unaligned(beta + i);
    v.store_unaligned(y + i);
  }
  for (; i < n; ++i) {
    float v = (x[i] - mean) * rstd;
    if (gamma) v *= gamma[i];
    if (beta) v += beta[i];
    y[i] = v;
  }
}

template <class A>
void layernorm_rows(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t r0, int64_t r1,
                    int64_t C, const float* gamma, const float* beta, float eps) {
  for (int64_t r = r0; r < r1; ++r) {
    float mean, rstd;
    row_stats<A>(x + r * ldx, C, eps, mean, rstd);
    norm_affine<A>(x + r * ldx, y + r * ldy, C, mean, rstd, gamma, beta);
  }
}

// y = ((x - mean) * rstd) * (1 + scale) + shift, then SiLU if act_silu.
template <class A>
void adaln_rows(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t r0, int64_t r1,
                int64_t C, int64_t rows_per_item, const float* ss, int64_t ld_ss, float eps,
                bool act_silu) {
  using B = xsimd::batch<float, A>;
  constexpr int64_t W = B::size;
  for (int64_t r = r0; r < r1; ++r) {
    const float* xr = x + r * ldx;
    float* yr = y + r * ldy;
    const float* scale = ss + (r / rows_per_item) * ld_ss;
    const float* shift = scale + C;
    float mean, rstd;
    row_stats<A>(xr, C, eps, mean, rstd);
    const B m(mean), rs(rstd), one(1.f);
    int64_t i = 0;
    for (; i + W <= C; i += W) {
      B v = (B::load_unaligned(xr + i) - m) * rs;
      v = simd::vfma(v, one + B::load_unaligned(scale + i), B::load_unaligned(shift + i));
      if (act_silu) v = act_vec<A>(v, Act::silu);
      v.store_unaligned(yr + i);
    }
    for (; i < C; ++i) {
      float v = (xr[i] - mean) * rstd * (1.f + scale[i]) + shift[i];
      yr[i] = act_silu ? act_scalar(v, Act::silu) : v;
    }
  }
}

template <class A>
void groupnorm_rows(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t r0, int64_t r1,
                    int64_t C, int64_t groups, const float* gamma, const float* beta, float eps) {
  const int64_t gs = C / groups;
  for (int64_t r = r0; r < r1; ++r)
    for (int64_t g = 0; g < groups; ++g) {
      const float* xg = x + r * ldx + g * gs;
      float mean, rstd;
      row_stats<A>(xg, gs, eps, mean, rstd);
      norm_affine<A>(xg, y + r * ldy + g * gs, gs, mean, rstd, gamma ? gamma + g * gs : nullptr,
                     beta ? beta + g * gs : nullptr);
    }
}

}  // namespace tmo::k::detail

#define TMO_NORM_INSTANTIATE(S, ARCH)                                                             \
  namespace tmo::k::detail {                                                                      \
  void f32_layernorm_##S(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t r0,          \
                         int64_t r1, int64_t C, const float* gamma, const float* beta,            \
                         float eps) {                                                             \
    layernorm_rows<ARCH>(x, ldx, y, ldy, r0, r1, C, gamma, beta, eps);                            \
  }                                                                                               \
  void f32_adaln_##S(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t r0, int64_t r1,  \
                     int64_t C, int64_t rows_per_item, const float* ss, int64_t ld_ss, float eps, \
                     bool act_silu) {                                                             \
    adaln_rows<ARCH>(x, ldx, y, ldy, r0, r1, C, rows_per_item, ss, ld_ss, eps, act_silu);         \
  }                                                                                               \
  void f32_groupnorm_##S(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t r0,          \
                         int64_t r1, int64_t C, int64_t groups, const float* gamma,               \
                         const float* beta, float eps) {                                          \
    groupnorm_rows<ARCH>(x, ldx, y, ldy, r0, r1, C, groups, gamma, beta, eps);                    \
  }                                                                                               \
  }
