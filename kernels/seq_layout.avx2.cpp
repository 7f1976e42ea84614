#include "kernels/seq_layout_impl.h"

namespace tmo::k::seq {
void f32_split_sum_avx2(const SplitSumArgs& a) { split_sum_impl<xsimd::fma3<xsimd::avx2>>(a); }
}  // namespace tmo::k::seq
