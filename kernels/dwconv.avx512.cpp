#include "kernels/dwconv_impl.h"

namespace tmo::k::seq {
void f32_dwconv_avx512(const DwconvArgs& a) { dwconv_impl<xsimd::avx512f>(a); }
}  // namespace tmo::k::seq
