// libFuzzer: arbitrary bytes as a .npy file (graph/npy.h parse_npy). tmo::Error is the only
// allowed outcome besides success; a returned array must hold exactly numel() values.
#include <cstdint>
#include <cstdlib>

#include "graph/npy.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    tmo::NpyArray a = tmo::parse_npy(data, size, "fuzz");
    int64_t n = 1;
    for (int64_t d : a.shape) {
      if (d < 0) std::abort();
      n *= d;
    }
    if (n != a.numel()) std::abort();
    size_t held = a.is_int ? a.i32.size() : a.f32.size();
    if (held != static_cast<size_t>(n) || (a.is_int ? !a.f32.empty() : !a.i32.empty()))
      std::abort();
    (void)a.shape_str();
  } catch (const tmo::Error&) {
  }
  return 0;
}
