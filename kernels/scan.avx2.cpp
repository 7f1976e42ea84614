#include "kernels/scan_impl.h"

namespace tmo::k::seq {
void f32_scan_avx2(const ScanArgs& a) { scan_impl<xsimd::fma3<xsimd::avx2>>(a); }
}  // namespace tmo::k::seq
