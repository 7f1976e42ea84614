// dwconv_causal on one xsimd arch (see kernels/dwconv.cpp for the public function).
#pragma once
#include "kernels/seq_impl.h"
#include "kernels/seq_math.h"

namespace tmo::k::seq {
namespace {

// One item b and block of nc (<= lanes) channels from c0, kernel width kw (KW > 0: the
// compile-time width of the fast path, KW == 0: any kw). Causal (forward):
//   y[n] = act(bias + sum_j W[:, j] * x[n - (kw-1) + j]),
// reverse: the same on the reversed sequence, i.e. y[n] = act(bias + sum_j W[:, j] * x[n + (kw-1) -
// j]). Out-of-range rows are zeros.
template <class A, int KW>
void dwconv_block(const DwconvArgs& s, int64_t b, int64_t c0, int64_t nc) {
  const int64_t kw = KW > 0 ? KW : s.Kw, N = s.N;
  // Tap j of the filter for these channels: W[c0 + lane, j] (W is (C, Kw)).
  constexpr int64_t L = vf<A>::size;
  alignas(64) float wt[L];
  vf<A> wfix[KW > 0 ? KW : 1];
  if (KW > 0) {
    for (int64_t j = 0; j < kw; ++j) {
      for (int64_t l = 0; l < L; ++l) wt[l] = l < nc ? s.W[(c0 + l) * kw + j] : 0.f;
      wfix[j] = vf<A>::load_aligned(wt);
    }
  }
  const vf<A> bias = s.bias ? load_part<A>(s.bias + c0, nc) : vf<A>(0.f);
  const float* xb = s.x + b * N * s.ldx + c0;
  float* yb = s.y + b * N * s.ldy + c0;
  for (int64_t n = 0; n < N; ++n) {
    vf<A> acc = bias;
    for (int64_t j = 0; j < kw; ++j) {
      const int64_t m = s.reverse ? n + (kw - 1) - j : n - (kw - 1) + j;
      if (m < 0 || m >= N) continue;
      vf<A> wj;
      if (KW > 0) {
        wj = wfix[j];
      } else {
        for (int64_t l = 0; l < L; ++l) wt[l] = l < nc ? s.W[(c0 + l) * kw + j] : 0.f;
        wj = vf<A>::load_aligned(wt);
      }
      acc = vfma<A>(wj, load_part<A>(xb + m * s.ldx, nc), acc);
    }
    if (s.silu) acc = silu_v<A>(acc);
    store_part<A>(yb + n * s.ldy, acc, nc);
  }
}

template <class A>
void dwconv_impl(const DwconvArgs& s) {
  constexpr int64_t L = vf<A>::size;
  const int64_t nblk = (s.C + L - 1) / L, tasks = s.B * nblk;
#pragma omp parallel for schedule(static) if (tasks > 1 && s.N * s.C * s.B > (1 << 14))
  for (int64_t t = 0; t < tasks; ++t) {
    const int64_t b = t / nblk, c0 = (t % nblk) * L, nc = std::min(L, s.C - c0);
    if (s.Kw == 4)
      dwconv_block<A, 4>(s, b, c0, nc);
    else
      dwconv_block<A, 0>(s, b, c0, nc);
  }
}

}  // namespace
}  // namespace tmo::k::seq
