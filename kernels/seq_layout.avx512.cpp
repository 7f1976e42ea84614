#include "kernels/seq_layout_impl.h"

namespace tmo::k::seq {
void f32_split_sum_avx512(const SplitSumArgs& a) { split_sum_impl<xsimd::avx512f>(a); }
}  // namespace tmo::k::seq
