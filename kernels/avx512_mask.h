// Internal, for *.avx512.cpp and *.amx.cpp: lane masks of partial 16-lane vectors.
#pragma once
#include <immintrin.h>

#include <cstdint>

namespace tmo::k::detail {

// The first n of 16 lanes (n <= 0: none).
inline __mmask16 first_lanes(int64_t n) {
  return n >= 16 ? __mmask16(0xffff) : n <= 0 ? __mmask16(0) : __mmask16((1u << n) - 1u);
}

}  // namespace tmo::k::detail
