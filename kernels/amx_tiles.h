// Internal, for *.amx.cpp only: the AMX tile configuration the kernels share.
// All eight tiles 16 rows x 64 bytes: an A tile holds 16 x 32 bf16, a B tile 16 pairs x 16
// columns of bf16 (the VNNI pair layout), a C tile 16 x 16 f32.
#pragma once
#include <immintrin.h>

#include <cstdint>

#include "kernels/avx512_mask.h"

namespace tmo::k::detail {

struct alignas(64) TileConfig {
  uint8_t palette = 1, start_row = 0, reserved[14] = {};
  uint16_t colsb[16] = {};
  uint8_t rows[16] = {};
};

// Tile configuration is per thread: every thread that runs tile code loads it first.
inline void configure_tiles_16x64() {
  TileConfig c;
  for (int i = 0; i < 8; ++i) {
    c.rows[i] = 16;
    c.colsb[i] = 64;
  }
  // GCC 12 does not see ldtilecfg read the struct and drops the stores above once this is
  // inlined (a #GP on the all-zero config): make them visible
  __asm__ __volatile__("" : : "r"(&c) : "memory");
  _tile_loadconfig(&c);
}

// One block of C (RT x 16 rows, RT = 1 or 2; 32 columns) over `steps` steps of 32 k:
//   C = sum_s A_s B_s,  A_s: rows of a from column 32 s (row stride lda elements),
//   B_s: the 16 x 32-column pair tiles at b0 + s b_step and b1 + s b_step (row stride ldb bytes)
// in four C tiles (tmm0-3), A in tmm4-5, B in tmm6-7; then C is stored to c (ldc floats).
template <int RT>
inline void tile_block_32(const uint16_t* a, int64_t lda, const uint16_t* b0, const uint16_t* b1,
                          int64_t b_step, int64_t ldb, int64_t steps, float* c, int64_t ldc) {
  _tile_zero(0);
  _tile_zero(1);
  if (RT == 2) {
    _tile_zero(2);
    _tile_zero(3);
  }
  for (int64_t s = 0; s < steps; ++s) {
    _tile_loadd(6, b0 + s * b_step, ldb);
    _tile_loadd(7, b1 + s * b_step, ldb);
    _tile_loadd(4, a + 32 * s, lda * 2);
    _tile_dpbf16ps(0, 4, 6);
    _tile_dpbf16ps(1, 4, 7);
    if (RT == 2) {
      _tile_loadd(5, a + 16 * lda + 32 * s, lda * 2);
      _tile_dpbf16ps(2, 5, 6);
      _tile_dpbf16ps(3, 5, 7);
    }
  }
  _tile_stored(0, c, ldc * 4);
  _tile_stored(1, c + 16, ldc * 4);
  if (RT == 2) {
    _tile_stored(2, c + 16 * ldc, ldc * 4);
    _tile_stored(3, c + 16 * ldc + 16, ldc * 4);
  }
}

}  // namespace tmo::k::detail
