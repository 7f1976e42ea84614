// Internal, for *.amx.cpp only: the AMX tile configuration the kernels share.
// All eight tiles 16 rows x 64 bytes: an A tile holds 16 x 32 bf16, a B tile 16 pairs x 16
// columns of bf16 (the VNNI pair layout), a C tile 16 x 16 f32.
#pragma once
#include <immintrin.h>

#include <cstdint>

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

}  // namespace tmo::k::detail
