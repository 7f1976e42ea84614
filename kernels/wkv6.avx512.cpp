#include "kernels/wkv6_impl.h"

namespace tmo::k::seq {
void f32_wkv6_avx512(const Wkv6Args& a) { wkv6_impl<xsimd::avx512f>(a); }
}  // namespace tmo::k::seq
