// RWKV-6 WKV (causal or bidirectional): public entry, checks, dispatch.
#include <string>

#include "kernels/error.h"
#include "kernels/wkv6_impl.h"
#include "kernels/dispatch.h"

namespace tmo::k {

namespace seq {
void f32_wkv6_sse2(const Wkv6Args& a) { wkv6_impl<xsimd::sse2>(a); }
}  // namespace seq

void wkv6(const float* r, int64_t ldr, const float* k, int64_t ldk, const float* v, int64_t ldv,
          const float* w, int64_t ldw, const float* u, float* y, int64_t ldy, int64_t B, int64_t N,
          int64_t D, int64_t hs, bool bidirectional) {
  if (B < 0 || N < 0 || D < 0) throw Error("wkv6: negative shape");
  if (hs <= 0 || hs % 2 || D % hs)
    throw Error("wkv6: head size " + std::to_string(hs) + " must be even and divide D " +
                std::to_string(D));
  if (y == r || y == k || y == v || y == w) throw Error("wkv6: y must not alias r, k, v or w");
  if (B == 0 || N == 0 || D == 0) return;
  seq::Wkv6Args a{r, k, v, w, u, ldr, ldk, ldv, ldw, y, ldy, B, N, D, hs, bidirectional};
  detail::kernels().wkv6(a);
}

}  // namespace tmo::k
