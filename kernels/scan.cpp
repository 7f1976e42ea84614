// Mamba-1 selective scan: public entry, checks (leading dims resolved), dispatch.
#include <string>

#include "kernels/error.h"
#include "kernels/scan_impl.h"
#include "kernels/dispatch.h"

namespace tmo::k {

namespace seq {
void f32_scan_sse2(const ScanArgs& a) { scan_impl<xsimd::sse2>(a); }
}  // namespace seq

void selective_scan(const ScanDesc& d, const float* u, const float* delta, const float* dt_bias,
                    const float* A, const float* Bm, const float* Cm, const float* Dskip,
                    const float* z, float* y) {
  if (d.B < 0 || d.N < 0 || d.d_inner < 0) throw Error("selective_scan: negative shape");
  if (d.d_state < 1)
    throw Error("selective_scan: d_state " + std::to_string(d.d_state) + " must be >= 1");
  if (!u || !delta || !A || !Bm || !Cm || !y)
    throw Error("selective_scan: u, delta, A, B, C and y are required");
  if (y == u || y == delta || y == z) throw Error("selective_scan: y must not alias u, delta or z");
  seq::ScanArgs a{d, u, delta, dt_bias, A, Bm, Cm, Dskip, z, y};
  auto def = [](int64_t& ld, int64_t v) {
    if (ld == 0) ld = v;
  };
  def(a.d.ldu, d.d_inner);
  def(a.d.lddelta, d.d_inner);
  def(a.d.ldz, d.d_inner);
  def(a.d.ldy, d.d_inner);
  def(a.d.ldB, d.d_state);
  def(a.d.ldC, d.d_state);
  if (d.B == 0 || d.N == 0 || d.d_inner == 0) return;
  detail::kernels().scan(a);
}

}  // namespace tmo::k
