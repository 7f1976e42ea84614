#include "kernels/gemm_impl.h"
namespace tmo::k::detail {
// 6 rows x 2 ymm (16 columns): 12 accumulators of the 16 registers; whole K per tile, or K in
// chunks of 128 panel rows (kc128).
void f32_gemm_6x2v_avx2(const GemmArgs& g, int64_t m0, int64_t m1, int64_t p0, int64_t p1) {
  for (int64_t p = p0; p < p1; ++p)
    gemm_f32_panel_rows<xsimd::fma3<xsimd::avx2>, 6, 2, 0>(g, m0, m1, p);
}
void f32_gemm_6x2v_kc128_avx2(const GemmArgs& g, int64_t m0, int64_t m1, int64_t p0, int64_t p1) {
  for (int64_t p = p0; p < p1; ++p)
    gemm_f32_panel_rows<xsimd::fma3<xsimd::avx2>, 6, 2, kKc>(g, m0, m1, p);
}
}  // namespace tmo::k::detail
