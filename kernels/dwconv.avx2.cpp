#include "kernels/dwconv_impl.h"

namespace tmo::k::seq {
void f32_dwconv_avx2(const DwconvArgs& a) { dwconv_impl<xsimd::fma3<xsimd::avx2>>(a); }
}  // namespace tmo::k::seq
