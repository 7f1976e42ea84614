#include "kernels/scan_impl.h"

namespace tmo::k::seq {
void f32_scan_avx512(const ScanArgs& a) { scan_impl<xsimd::avx512f>(a); }
}  // namespace tmo::k::seq
