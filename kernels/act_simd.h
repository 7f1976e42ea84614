// SIMD activations on xsimd batches, the same formulas as act_scalar (act.h).
#pragma once
#include <type_traits>
#include "kernels/simd.h"

#include "kernels/act.h"

namespace tmo::k::detail {

constexpr float kLog2e = 1.44269504088896341f;

// 2^x for x <= 127 (softmax: x = S - m <= kSlack; GELU: x = -u^2 log2(e) <= 0); 0 for
// x < -126 and x = -inf (results below 2^-126 are flushed); NaN stays NaN. Within 1 ulp of
// the exact 2^x (checked against the exact value on [-126, 8]):
//   n = round(x), r = x - n in [-1/2, 1/2] (exact), 2^r = 1 + r P5(r) (Cephes' exp2f
//   minimax polynomial), 2^x = 2^r 2^n (AVX-512: scalef; else n + 127 in the exponent bits).
template <class A>
inline xsimd::batch<float, A> exp2_flush(xsimd::batch<float, A> x) {
  using B = xsimd::batch<float, A>;
  const B n = xsimd::nearbyint(x), r = x - n;
  B p = simd::vfma(B(1.535336188319500e-4f), r, B(1.339887440266574e-3f));
  p = simd::vfma(p, r, B(9.618437357674640e-3f));
  p = simd::vfma(p, r, B(5.550332471162809e-2f));
  p = simd::vfma(p, r, B(2.402264791363012e-1f));
  p = simd::vfma(p, r, B(6.931472028550421e-1f));
  p = simd::vfma(p, r, B(1.f));
#if defined(__AVX512F__)
  if constexpr (B::size == 16) {
    // not x < -126 (NaN passes): p 2^n, else 0
    const __mmask16 keep = _mm512_cmp_ps_mask(x, _mm512_set1_ps(-126.f), _CMP_NLT_UQ);
    return _mm512_maskz_scalef_ps(keep, p, n);
  } else
#endif
  {
    using I = xsimd::batch<int32_t, A>;
    const B scale = xsimd::bitwise_cast<B>((xsimd::to_int(n) + I(127)) << 23);
    return xsimd::select(x < B(-126.f), B(0.f), p * scale);
  }
}

// gelu_scalar (act.h) on a batch, term by term; 1 / (1 + p u) from rcp14 and one Newton step
// on AVX-512 (relative error below 2^-26: within an ulp of the division).
template <class A>
inline xsimd::batch<float, A> gelu_vec(xsimd::batch<float, A> x) {
  using B = xsimd::batch<float, A>;
  const B u = xsimd::min(xsimd::abs(x) * B(kSqrtHalf), B(kGeluUMax));
  const B d = simd::vfma(B(kGeluP), u, B(1.f));
  B t;
#if defined(__AVX512F__)
  if constexpr (B::size == 16) {
    const __m512 r0 = _mm512_rcp14_ps(d);
    t = _mm512_mul_ps(r0, _mm512_fnmadd_ps(d, r0, _mm512_set1_ps(2.f)));
  } else
#endif
    t = B(1.f) / d;
  B poly = simd::vfma(B(kGeluA5), t, B(kGeluA4));
  poly = simd::vfma(poly, t, B(kGeluA3));
  poly = simd::vfma(poly, t, B(kGeluA2));
  poly = simd::vfma(poly, t, B(kGeluA1));
  const B h = B(0.5f) * (poly * t) * exp2_flush<A>(-(u * u) * B(kLog2e));
  return x * xsimd::select(x >= B(0.f), B(1.f) - h, h);
}

template <class A>
inline xsimd::batch<float, A> act_vec(xsimd::batch<float, A> x, Act a) {
  using B = xsimd::batch<float, A>;
  const B one(1.f), zero(0.f);
  switch (a) {
    case Act::gelu:
      return gelu_vec<A>(x);
    case Act::silu:
      return x / (one + xsimd::exp(-x));
    case Act::quick_gelu:
      return x / (one + xsimd::exp(B(-1.702f) * x));
    case Act::relu:
      return xsimd::max(x, zero);
    case Act::relu_sq: {
      B r = xsimd::max(x, zero);
      return r * r;
    }
    case Act::sigmoid:
      return one / (one + xsimd::exp(-x));
    case Act::tanh:
      return xsimd::tanh(x);
    case Act::none:
      return x;
  }
  return x;
}

// Largest element of a batch.
template <class A>
inline float hmax(xsimd::batch<float, A> v) {
  if constexpr (std::is_same_v<A, xsimd::avx512f>) return _mm512_reduce_max_ps(v);
  alignas(64) float t[xsimd::batch<float, A>::size];
  v.store_aligned(t);
  float m = t[0];
  for (size_t i = 1; i < xsimd::batch<float, A>::size; ++i) m = t[i] > m ? t[i] : m;
  return m;
}

}  // namespace tmo::k::detail
