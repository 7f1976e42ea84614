// split_sum on one xsimd arch (see kernels/seq_layout.cpp for the public functions).
#pragma once
#include <cstring>

#include "kernels/parallel.h"
#include "kernels/seq_impl.h"
#include "kernels/seq_math.h"

namespace tmo::k::seq {
namespace {

// y[c] = p[c] + q[c], c < n
template <class A>
inline void add_row(const float* p, const float* q, float* y, int64_t n) {
  constexpr int64_t W = vf<A>::size;
  int64_t c = 0;
  for (; c + W <= n; c += W)
    (vf<A>::load_unaligned(p + c) + vf<A>::load_unaligned(q + c)).store_unaligned(y + c);
  for (; c < n; ++c) y[c] = p[c] + q[c];
}

// a'[j] = X[2j, :C] + X[2j+1, C:],  b'[j] = X[2j, C:] + X[2j+1, :C]
// With s.Y (split_sum fused with the next interleave): Y[2j] = [a'[j] | b'[j]],
// Y[2j+1] = [b'[j] | a'[j]], a' and b' never stored on their own.
template <class A>
void split_sum_impl(const SplitSumArgs& s) {
  const int64_t rows = s.B * s.T, C = s.C;
  detail::parallel_for(rows, rows * C > (1 << 15), [&](int64_t r) {
    const float* x0 = s.X + (2 * r) * 2 * C;  // X[b, 2j], with r = b*T + j
    const float* x1 = x0 + 2 * C;             // X[b, 2j+1]
    if (s.Y) {
      float* y0 = s.Y + (2 * r) * 2 * C;
      float* y1 = y0 + 2 * C;
      add_row<A>(x0, x1 + C, y0, C);
      add_row<A>(x0 + C, x1, y0 + C, C);
      std::memcpy(y1, y0 + C, sizeof(float) * size_t(C));
      std::memcpy(y1 + C, y0, sizeof(float) * size_t(C));
      return;
    }
    add_row<A>(x0, x1 + C, s.a + r * s.lda, C);
    add_row<A>(x0 + C, x1, s.b + r * s.ldb, C);
  });
}

}  // namespace
}  // namespace tmo::k::seq
