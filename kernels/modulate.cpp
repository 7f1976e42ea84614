// Small element-wise kernels the graph needs between the big ones. Plain loops: the
// compiler vectorises them for the baseline ISA, and they are memory-bound anyway.
#include "kernels/kernels.h"
#include "kernels/parallel.h"

namespace tmo::k {

// y = x * (1 + scale[item]) + shift[item]
void modulate(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t rows, int64_t C,
              int64_t rows_per_item, const float* ss, int64_t ld_ss) {
  detail::parallel_for(rows, rows * C > 32768, [&](int64_t r) {
    const float* sc = ss + (r / rows_per_item) * ld_ss;
    const float* sh = sc + C;
    const float* xr = x + r * ldx;
    float* yr = y + r * ldy;
    for (int64_t c = 0; c < C; ++c) yr[c] = xr[c] * (1.0f + sc[c]) + sh[c];
  });
}

// y = a + b * v[c]
void mul_col(const float* a, int64_t lda, const float* b, int64_t ldb, const float* v, float* y,
             int64_t ldy, int64_t rows, int64_t cols) {
  detail::parallel_for(rows, rows * cols > 32768, [&](int64_t r) {
    const float* ar = a + r * lda;
    const float* br = b + r * ldb;
    float* yr = y + r * ldy;
    for (int64_t c = 0; c < cols; ++c) yr[c] = ar[c] + br[c] * v[c];
  });
}

}  // namespace tmo::k
