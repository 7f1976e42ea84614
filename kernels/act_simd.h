// SIMD activations on xsimd batches, the same formulas as act_scalar (act.h).
#pragma once
#include <type_traits>
#include "kernels/simd.h"

#include "kernels/act.h"

namespace tmo::k::detail {

template <class A>
inline xsimd::batch<float, A> act_vec(xsimd::batch<float, A> x, Act a) {
  using B = xsimd::batch<float, A>;
  const B one(1.f), zero(0.f);
  switch (a) {
    case Act::gelu:
      return B(0.5f) * x * (one + xsimd::erf(x * B(0.70710678118654752f)));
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
