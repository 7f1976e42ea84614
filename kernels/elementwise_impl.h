// Element-wise row kernels templated on the xsimd architecture (vector body + scalar tail).
#pragma once
#include "kernels/simd.h"

#include "kernels/act_simd.h"

namespace tmo::k::detail {

template <class A>
void act_row(float* x, int64_t n, Act act) {
  using B = xsimd::batch<float, A>;
  constexpr int64_t W = B::size;
  int64_t i = 0;
  for (; i + W <= n; i += W) act_vec<A>(B::load_unaligned(x + i), act).store_unaligned(x + i);
  for (; i < n; ++i) x[i] = act_scalar(x[i], act);
}

// y = x * act(g)
template <class A>
void mul_act_row(const float* x, const float* g, float* y, int64_t n, Act act) {
  using B = xsimd::batch<float, A>;
  constexpr int64_t W = B::size;
  int64_t i = 0;
  for (; i + W <= n; i += W)
    (B::load_unaligned(x + i) * act_vec<A>(B::load_unaligned(g + i), act)).store_unaligned(y + i);
  for (; i < n; ++i) y[i] = x[i] * act_scalar(g[i], act);
}

// y = alpha a + beta b
template <class A>
void axpby_row(float alpha, const float* a, float beta, const float* b, float* y, int64_t n) {
  using B = xsimd::batch<float, A>;
  constexpr int64_t W = B::size;
  const B va(alpha), vb(beta);
  int64_t i = 0;
  // Which product is rounded before the fused one: beta b on AVX2, alpha a on AVX-512, the
  // orders these paths have always had (GCC's contraction chose AVX-512's), kept so that
  // their outputs stay the same bits.
  for (; i + W <= n; i += W) {
    const B xa = B::load_unaligned(a + i), xb = B::load_unaligned(b + i);
    if constexpr (B::size == 16)
      simd::vfma(vb, xb, va * xa).store_unaligned(y + i);
    else
      simd::vfma(va, xa, vb * xb).store_unaligned(y + i);
  }
  for (; i < n; ++i) y[i] = alpha * a[i] + beta * b[i];
}

// y = x + v
template <class A>
void add_row_row(const float* x, const float* v, float* y, int64_t n) {
  using B = xsimd::batch<float, A>;
  constexpr int64_t W = B::size;
  int64_t i = 0;
  for (; i + W <= n; i += W)
    (B::load_unaligned(x + i) + B::load_unaligned(v + i)).store_unaligned(y + i);
  for (; i < n; ++i) y[i] = x[i] + v[i];
}

// x = exp(x - max x) / sum exp(x - max x)
template <class A>
void softmax_row(float* x, int64_t n) {
  using B = xsimd::batch<float, A>;
  constexpr int64_t W = B::size;
  float mx = -INFINITY;
  int64_t i = 0;
  if (n >= W) {
    B vm = B::load_unaligned(x);
    for (i = W; i + W <= n; i += W) vm = xsimd::max(vm, B::load_unaligned(x + i));
    mx = hmax<A>(vm);
  }
  for (; i < n; ++i) mx = x[i] > mx ? x[i] : mx;
  const B bm(mx);
  B vs(0.f);
  for (i = 0; i + W <= n; i += W) {
    B e = xsimd::exp(B::load_unaligned(x + i) - bm);
    e.store_unaligned(x + i);
    vs += e;
  }
  float s = xsimd::hadd(vs);
  for (; i < n; ++i) {
    x[i] = std::exp(x[i] - mx);
    s += x[i];
  }
  const float inv = 1.f / s;
  const B bi(inv);
  for (i = 0; i + W <= n; i += W) (B::load_unaligned(x + i) * bi).store_unaligned(x + i);
  for (; i < n; ++i) x[i] *= inv;
}

}  // namespace tmo::k::detail

#define TMO_ELEMENTWISE_INSTANTIATE(S, ARCH)                                                \
  namespace tmo::k::detail {                                                                \
  void f32_act_row_##S(float* x, int64_t n, Act act) { act_row<ARCH>(x, n, act); }          \
  void f32_mul_act_row_##S(const float* x, const float* g, float* y, int64_t n, Act act) {  \
    mul_act_row<ARCH>(x, g, y, n, act);                                                     \
  }                                                                                         \
  void f32_axpby_row_##S(float alpha, const float* a, float beta, const float* b, float* y, \
                         int64_t n) {                                                       \
    axpby_row<ARCH>(alpha, a, beta, b, y, n);                                               \
  }                                                                                         \
  void f32_add_row_row_##S(const float* x, const float* v, float* y, int64_t n) {           \
    add_row_row<ARCH>(x, v, y, n);                                                          \
  }                                                                                         \
  void f32_softmax_row_##S(float* x, int64_t n) { softmax_row<ARCH>(x, n); }                \
  }
