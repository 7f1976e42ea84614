#include "kernels/gemm_impl.h"
namespace tmo::k::detail {
// 6 rows x 4 zmm (64 columns): 24 accumulators of the 32 registers; whole K per tile, or K in
// chunks of 128 panel rows (kc128).
void f32_gemm_6x4v_avx512(const GemmArgs& g, int64_t m0, int64_t m1, int64_t p0, int64_t p1) {
  for (int64_t p = p0; p < p1; ++p) gemm_f32_panel_rows<xsimd::avx512f, 6, 4, 0>(g, m0, m1, p);
}
void f32_gemm_6x4v_kc128_avx512(const GemmArgs& g, int64_t m0, int64_t m1, int64_t p0, int64_t p1) {
  for (int64_t p = p0; p < p1; ++p) gemm_f32_panel_rows<xsimd::avx512f, 6, 4, kKc>(g, m0, m1, p);
}
}  // namespace tmo::k::detail
