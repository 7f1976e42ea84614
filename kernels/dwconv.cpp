// Depthwise causal conv (Mamba's conv1d, kernel 4): public entry, checks, dispatch.
#include <string>

#include "kernels/dwconv_impl.h"
#include "kernels/dispatch.h"
#include "kernels/error.h"

namespace tmo::k {

namespace seq {
void f32_dwconv_sse2(const DwconvArgs& a) { dwconv_impl<xsimd::sse2>(a); }
}  // namespace seq

void dwconv_causal(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t B, int64_t N,
                   int64_t C, const float* W, int64_t Kw, const float* bias, bool silu,
                   bool reverse) {
  if (B < 0 || N < 0 || C < 0) throw Error("dwconv_causal: negative shape");
  if (Kw < 1) throw Error("dwconv_causal: kernel width " + std::to_string(Kw) + " must be >= 1");
  if (x == y) throw Error("dwconv_causal: x and y must not alias");
  seq::DwconvArgs a{x, ldx, y, ldy, B, N, C, W, Kw, bias, silu, reverse};
  detail::kernels().dwconv(a);
}

}  // namespace tmo::k
