// Private SIMD helpers of the sequence kernels (wkv6, selective_scan, dwconv_causal, split_sum),
// templated on the xsimd arch. Everything is in an anonymous namespace: each ISA translation
// unit gets its own copy, so no AVX-512 code can leak into the baseline path at link time.
#pragma once
// GCC 12 reports a false "may be used uninitialized" inside its own avx512fintrin.h
// (_mm512_undefined_ps) when xsimd::exp is inlined at -O3. Silenced only in the translation
// units of the sequence kernels, the ones that include this private header.
#pragma GCC diagnostic ignored "-Wmaybe-uninitialized"
#include <xsimd/xsimd.hpp>

#include <algorithm>
#include <cstdint>
#include <cstring>

namespace tmo::k::seq {
namespace {

template <class A>
using vf = xsimd::batch<float, A>;

// a * b + c, one rounding where the arch has FMA (xsimd 8.1 does not map avx512f's fma).
template <class A>
inline vf<A> vfma(vf<A> a, vf<A> b, vf<A> c) {
  return xsimd::fma(a, b, c);
}
#if defined(__AVX512F__)
template <>
inline vf<xsimd::avx512f> vfma<xsimd::avx512f>(vf<xsimd::avx512f> a, vf<xsimd::avx512f> b,
                                               vf<xsimd::avx512f> c) {
  return _mm512_fmadd_ps(a, b, c);
}
#endif

// The first n (<= lanes) floats at p, zeros in the other lanes.
template <class A>
inline vf<A> load_part(const float* p, int64_t n) {
  if (n == int64_t(vf<A>::size)) return vf<A>::load_unaligned(p);
  alignas(64) float t[vf<A>::size] = {};
  std::memcpy(t, p, size_t(n) * sizeof(float));
  return vf<A>::load_aligned(t);
}
// Stores the first n (<= lanes) lanes of x at p.
template <class A>
inline void store_part(float* p, vf<A> x, int64_t n) {
  if (n == int64_t(vf<A>::size)) return x.store_unaligned(p);
  alignas(64) float t[vf<A>::size];
  x.store_aligned(t);
  std::memcpy(p, t, size_t(n) * sizeof(float));
}

// silu(x) = x * sigmoid(x) = x / (1 + exp(-x))
template <class A>
inline vf<A> silu_v(vf<A> x) {
  return x / (vf<A>(1.f) + xsimd::exp(-x));
}
// softplus(x) = log(1 + exp(x)), or x when x > 20 (PyTorch's threshold, beta 1).
template <class A>
inline vf<A> softplus_v(vf<A> x) {
  return xsimd::select(x > vf<A>(20.f), x, xsimd::log1p(xsimd::exp(x)));
}

}  // namespace
}  // namespace tmo::k::seq
