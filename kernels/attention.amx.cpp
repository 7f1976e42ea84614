// bf16 attention on AMX tiles (AttnDesc::bf16, CPUs with AMX-BF16; see kernels.h). What it
// computes, the Kv / Vv pair layouts, the softmax and the task split are shared with the
// AVX512-BF16 kernel (attention_bf16_impl.h); here the two products run on tiles, per block
// of 32 query rows (two 16-row A tiles; 16 for the last block if it fits):
//   S = Qb Kv: 2 x 2 C tiles of 16 x 16 f32 per 32 keys, summed over dhp in steps of 32,
//       stored to a 32 x nkp f32 buffer;
//   O = P Vv:  2 x 2 C tiles per 32 output channels, over the keys in steps of 32 (O stays
//       in tiles for all keys).
// Tiles: C 0-3, A 4-5, B 6-7, all 16 x 64 bytes.
#include <immintrin.h>

#include <algorithm>

#include "kernels/amx_tiles.h"
#include "kernels/attention_bf16_impl.h"
#include "kernels/dense_isa.h"

namespace tmo::k::detail {

namespace {
using namespace bf16attn;

constexpr int64_t kRowBlock = 32;  // query rows per block: two A tiles

// Query rows [n, n + rows) (rows <= 32; RT = 1 or 2 row tiles) of item b, head h.
template <int RT>
void block(const AttnDesc& d, const float* q, float* o, int64_t b, int64_t h, int64_t n,
           int64_t rows, int64_t nk, int64_t nkp, int64_t dhp, Scratch& s) {
  const int64_t dh = d.dh, chunks = dhp / 32;
  uint16_t* qb = s.qb.data();
  pack_q(d, q, b, h, n, rows, RT * 16, dhp, qb);
  const int64_t maxlim = d.causal ? std::min(nk, n + rows) : nk;
  const int64_t kr = round_up(maxlim, 32);  // keys computed
  float* S = s.s.data();
  uint16_t* P = s.p.data();
  const int64_t ldS = nkp, ldP = nkp;
  const uint16_t* kv = s.kv.data();
  const uint16_t* vv = s.vv.data();

  // S = Qb K^T
  for (int64_t j0 = 0; j0 < kr; j0 += 32) {
    const uint16_t* kt = kv + (j0 / 16) * chunks * 512;
    tile_block_32<RT>(qb, dhp, kt, kt + chunks * 512, 512, 64, chunks, S + j0, ldS);
  }

  // softmax per row: P = bf16(2^(t - m)), inv = 1 / sum P; the pad rows of the last A tile
  // get the last row's (any finite values)
  float inv[kRowBlock];
  for (int64_t i = 0; i < RT * 16; ++i) {
    const int64_t ii = std::min(i, rows - 1);
    const int64_t lim = d.causal ? std::min(nk, n + ii + 1) : nk;
    inv[i] = softmax_row_bf16(d, S + i * ldS, P + i * ldP, lim, kr);
  }

  // O = P V, 32 output channels at a time
  alignas(64) float buf[32 * 32];
  for (int64_t cb = 0; cb < chunks; ++cb) {
    const uint16_t* vt = vv + 2 * cb * 512;
    tile_block_32<RT>(P, ldP, vt, vt + 512, (dhp / 16) * 512, 64, kr / 32, buf, 32);
    const int64_t ncols = std::min<int64_t>(32, dh - cb * 32);
    for (int64_t i = 0; i < rows; ++i) {
      float* orow = o + (b * d.Nq + n + i) * d.ldo + h * dh + cb * 32;
      const __m512 vi = _mm512_set1_ps(inv[i]);
      _mm512_mask_storeu_ps(orow, first_lanes(ncols),
                            _mm512_mul_ps(_mm512_load_ps(buf + i * 32), vi));
      _mm512_mask_storeu_ps(orow + 16, first_lanes(ncols - 16),
                            _mm512_mul_ps(_mm512_load_ps(buf + i * 32 + 16), vi));
    }
  }
}

// Rows [n0, n1) of item b, head h (scratch prepared, tiles configured).
void task(const AttnDesc& d, const float* q, const float* k, const float* v, float* o,
          const int32_t* kv_valid, int64_t b, int64_t h, int64_t n0, int64_t n1) {
  Scratch& s = scratch();
  const int64_t nk = pack_head(d, k, v, kv_valid, b, h, s, Layout::tiles);
  const int64_t nkp = round_up(nk, 32), dhp = round_up(d.dh, 32);
  for (int64_t n = n0; n < n1; n += kRowBlock) {
    const int64_t rows = std::min(kRowBlock, n1 - n);
    if (rows > 16)
      block<2>(d, q, o, b, h, n, rows, nk, nkp, dhp, s);
    else
      block<1>(d, q, o, b, h, n, rows, nk, nkp, dhp, s);
  }
}
}  // namespace

void bf16_attention_amx(const AttnDesc& d, const float* q, const float* k, const float* v, float* o,
                        const int32_t* kv_valid) {
  run_tasks(
      d, kRowBlock,
      [&] {
        scratch().prepare(d, kRowBlock, kRowBlock);
        configure_tiles_16x64();
      },
      [&](int64_t b, int64_t h, int64_t n0, int64_t n1) {
        task(d, q, k, v, o, kv_valid, b, h, n0, n1);
      },
      [] { _tile_release(); });
}

}  // namespace tmo::k::detail
