#include "kernels/wkv6_impl.h"

namespace tmo::k::seq {
void f32_wkv6_avx2(const Wkv6Args& a) { wkv6_impl<xsimd::fma3<xsimd::avx2>>(a); }
}  // namespace tmo::k::seq
