// The two-person sequence layout (interleave / split_sum), padding and RWKV's token shift:
// memory-bound copies. Row copies go through memcpy/memset (glibc picks its AVX2/AVX-512
// variant at run time); split_sum's adds go through kernels/seq_layout_impl.h.
#include <cstring>
#include <string>

#include "kernels/error.h"
#include "kernels/parallel.h"
#include "kernels/seq_layout_impl.h"
#include "kernels/dispatch.h"

namespace tmo::k {

namespace {
constexpr int64_t kParallelFloats = 1 << 15;  // below this, one thread copies faster
void check_dims(const char* op, int64_t B, int64_t T, int64_t C) {
  if (B < 0 || T < 0 || C < 0)
    throw Error(std::string(op) + ": negative shape (B " + std::to_string(B) + ", T " +
                std::to_string(T) + ", C " + std::to_string(C) + ")");
}
}  // namespace

namespace seq {
void f32_split_sum_sse2(const SplitSumArgs& a) { split_sum_impl<xsimd::sse2>(a); }
}  // namespace seq

// X[b, 2j] = [a[b,j] | b[b,j]],  X[b, 2j+1] = [b[b,j] | a[b,j]]
void interleave(const float* a, int64_t lda, const float* b, int64_t ldb, float* X, int64_t B,
                int64_t T, int64_t C) {
  check_dims("interleave", B, T, C);
  const int64_t rows = B * T;
  const size_t bytes = size_t(C) * sizeof(float);
  detail::parallel_for(rows, rows * C > kParallelFloats, [&](int64_t r) {
    float* x0 = X + 2 * r * 2 * C;
    float* x1 = x0 + 2 * C;
    std::memcpy(x0, a + r * lda, bytes);
    std::memcpy(x0 + C, b + r * ldb, bytes);
    std::memcpy(x1, b + r * ldb, bytes);
    std::memcpy(x1 + C, a + r * lda, bytes);
  });
}

void split_sum(const float* X, float* a, int64_t lda, float* b, int64_t ldb, int64_t B, int64_t T,
               int64_t C) {
  check_dims("split_sum", B, T, C);
  seq::SplitSumArgs s{X, a, b, lda, ldb, B, T, C};
  detail::kernels().split_sum(s);
}

void split_sum_interleave(const float* X, float* Y, int64_t B, int64_t T, int64_t C) {
  check_dims("split_sum_interleave", B, T, C);
  if (X == Y) throw Error("split_sum_interleave: X and Y must not be the same array");
  seq::SplitSumArgs s{X, nullptr, nullptr, 0, 0, B, T, C, Y};
  detail::kernels().split_sum(s);
}

// y[b, t, :] = t < valid[b] ? x[b, t, :] : 0, one row per task
void zero_padded(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t B, int64_t T,
                 int64_t C, const int32_t* valid) {
  check_dims("zero_padded", B, T, C);
  if (x == y && ldx != ldy) throw Error("zero_padded: in place needs ldx == ldy");
  const int64_t rows = B * T;
  const size_t bytes = size_t(C) * sizeof(float);
  detail::parallel_for(rows, rows * C > kParallelFloats, [&](int64_t r) {
    const int64_t b = r / T, t = r % T;
    if (valid && t >= valid[b])
      std::memset(y + r * ldy, 0, bytes);
    else if (x != y)
      std::memcpy(y + r * ldy, x + r * ldx, bytes);
  });
}

// y[n, c] = x[n - d, c] for (c mod hs) < hs/2, x[n + d, c] otherwise; zero outside 0..N-1
void token_shift(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t B, int64_t N,
                 int64_t D, int64_t hs, int64_t d) {
  check_dims("token_shift", B, N, D);
  if (hs <= 0 || hs % 2 || D % hs)
    throw Error("token_shift: head size " + std::to_string(hs) + " must be even and divide D " +
                std::to_string(D));
  if (x == y) throw Error("token_shift: x and y must not alias");
  const int64_t half = hs / 2, H = D / hs;
  const size_t bytes = size_t(half) * sizeof(float);
  detail::parallel_for(B * N, B * N * D > kParallelFloats, [&](int64_t r) {
    const int64_t b = r / N, n = r % N;
    const int64_t lo = n - d, hi = n + d;  // source rows of the two halves
    float* yr = y + r * ldy;
    for (int64_t h = 0; h < H; ++h) {
      float* yh = yr + h * hs;
      if (lo >= 0 && lo < N)
        std::memcpy(yh, x + (b * N + lo) * ldx + h * hs, bytes);
      else
        std::memset(yh, 0, bytes);
      if (hi >= 0 && hi < N)
        std::memcpy(yh + half, x + (b * N + hi) * ldx + h * hs + half, bytes);
      else
        std::memset(yh + half, 0, bytes);
    }
  });
}

}  // namespace tmo::k
