// bf16 attention on AVX512-BF16 dot products (AttnDesc::bf16 on CPUs with AVX512-BF16 and no
// AMX, or AMX switched off; see kernels.h). It computes what the AMX kernel computes, from
// the same pairs of bf16, softmax and task split (attention_bf16_impl.h); only the two
// products differ: VDPBF16PS on register tiles of MR <= 6 query rows, one row group at a time
// (S, softmax and O of 6 rows before the next 6, so S and P stay in L1):
//   S[i][key] = sum over channel pairs of Qb[i][pair] . Kv[pair][key]
//               a tile of MR rows x NG (4, or 1 to 3 at the end) vectors of 16 keys; per pair,
//               one broadcast dword of Qb per row and NG vectors of one run of Kv;
//   O[i][c]   = sum over key pairs of P[i][pair] . Vv[pair][c]
//               MR rows x NG vectors of 16 channels, P broadcast one key pair at a time.
// Kv and Vv in Layout::rows: each step reads one run of bytes and an operand streams from
// L2 in order (the AMX tiles' layout made four streams of 1 KiB runs). Qb of a task's rows
// is packed once, before its first row group: its rows lie ldq apart in the fused QKV
// rows, and fetched 6 at a time they stalled every group.
// Both sums run in float32 over exact bf16 products, two per dword, as on the AMX tiles.
#include <immintrin.h>

#include <algorithm>
#include <cstring>

#include "kernels/attention_bf16_impl.h"
#include "kernels/dense_isa.h"

namespace tmo::k::detail {

namespace {
using namespace bf16attn;

constexpr int kMR = 6;  // query rows per register tile

// The dword (bf16 pair) at p, broadcast to 16 lanes.
inline __m512bh pair_bcast(const uint16_t* p) {
  int32_t x;
  std::memcpy(&x, p, sizeof x);
  return (__m512bh)_mm512_set1_epi32(x);
}

// S rows 0..MR-1 (ld ldS) of NG vectors of 16 keys, from Qb rows (ld dhp) and one block of
// Kv (Layout::rows: a channel pair's NG x 16 key dwords in one run, ldp u16 per pair).
template <int MR, int NG>
inline void s_tile(const uint16_t* qb, int64_t dhp, const uint16_t* kb, int64_t ldp, float* S,
                   int64_t ldS) {
  const int64_t pairs = dhp / 2;
  if (pairs < 1) __builtin_unreachable();  // dh >= 1: no zeroed copy of acc in memory
  __m512 acc[MR][NG];
  for (int r = 0; r < MR; ++r)
    for (int g = 0; g < NG; ++g) acc[r][g] = _mm512_setzero_ps();
  for (int64_t i = 0; i < pairs; ++i) {
    __m512bh bk[NG];
    for (int g = 0; g < NG; ++g) bk[g] = (__m512bh)_mm512_loadu_si512(kb + i * ldp + g * 32);
    for (int r = 0; r < MR; ++r) {
      const __m512bh a = pair_bcast(qb + r * dhp + 2 * i);
      for (int g = 0; g < NG; ++g) acc[r][g] = _mm512_dpbf16_ps(acc[r][g], a, bk[g]);
    }
  }
  for (int r = 0; r < MR; ++r)
    for (int g = 0; g < NG; ++g) _mm512_storeu_ps(S + r * ldS + g * 16, acc[r][g]);
}

// o rows 0..MR-1 (o, ld ldo), channels 16 g0 .. 16 (g0 + NG) - 1 (those below dh), times
// inv[r]: P rows (ld ldP) over the first `pairs` key pairs, and Vv (Layout::rows: a key
// pair's row of dhp dwords).
// ob set: o in bf16 there instead (rows ldob apart; dh a multiple of 16).
template <int MR, int NG>
inline void o_tile(const uint16_t* P, int64_t ldP, const uint16_t* vv, int64_t dhp, int64_t g0,
                   int64_t pairs, const float* inv, float* o, int64_t ldo, int64_t dh, uint16_t* ob,
                   int64_t ldob) {
  if (pairs < 1) __builtin_unreachable();  // rows() calls it with keys only
  __m512 acc[MR][NG];
  for (int r = 0; r < MR; ++r)
    for (int g = 0; g < NG; ++g) acc[r][g] = _mm512_setzero_ps();
  const uint16_t* vt = vv + g0 * 32;
  for (int64_t i = 0; i < pairs; ++i) {
    __m512bh bv[NG];
    for (int g = 0; g < NG; ++g) bv[g] = (__m512bh)_mm512_loadu_si512(vt + i * 2 * dhp + g * 32);
    for (int r = 0; r < MR; ++r) {
      const __m512bh a = pair_bcast(P + r * ldP + 2 * i);
      for (int g = 0; g < NG; ++g) acc[r][g] = _mm512_dpbf16_ps(acc[r][g], a, bv[g]);
    }
  }
  for (int r = 0; r < MR; ++r) {
    const __m512 vi = _mm512_set1_ps(inv[r]);
    for (int g = 0; g < NG; ++g) {
      const int64_t c = (g0 + g) * 16;
      const __m512 x = _mm512_mul_ps(acc[r][g], vi);
      if (ob) {
        if (c < dh)
          _mm256_storeu_si256(reinterpret_cast<__m256i*>(ob + r * ldob + c),
                              (__m256i)_mm512_cvtneps_pbh(x));
      } else {
        _mm512_mask_storeu_ps(o + r * ldo + c, first_lanes(dh - c), x);
      }
    }
  }
}

// Query rows n .. n + MR - 1 of item b, head h (Kv, Vv of the head packed in s).
template <int MR>
void rows(const AttnDesc& d, float* o, int64_t b, int64_t h, int64_t n0, int64_t n, int64_t nk,
          int64_t nkp, int64_t dhp, Scratch& s) {
  const uint16_t* qb = s.qb.data() + (n - n0) * dhp;  // packed by task()
  const int64_t maxlim = d.causal ? std::min(nk, n + MR) : nk;
  const int64_t kr = round_up(maxlim, 32);  // keys given a weight P (0 past a row's keys)
  float* S = s.s.data();
  uint16_t* P = s.p.data();
  const int64_t ldS = nkp, ldP = nkp;
  // S = Qb K^T over the keys any row sees, rounded up to 16: one block of 64 keys at a time,
  // then 16 to 48 keys of the last block (its own nb keys per pair, or 64 when causal)
  int64_t j0 = 0;
  const uint16_t* kv = s.kv.data();
  for (; j0 + 64 <= maxlim; j0 += 64) s_tile<MR, 4>(qb, dhp, kv + j0 * dhp, 128, S + j0, ldS);
  if (j0 < maxlim) {
    const int64_t ldp = 2 * std::min<int64_t>(64, nkp - j0);
    const uint16_t* kb = kv + j0 * dhp;
    switch ((maxlim - j0 + 15) / 16) {
      case 1:
        s_tile<MR, 1>(qb, dhp, kb, ldp, S + j0, ldS);
        break;
      case 2:
        s_tile<MR, 2>(qb, dhp, kb, ldp, S + j0, ldS);
        break;
      case 3:
        s_tile<MR, 3>(qb, dhp, kb, ldp, S + j0, ldS);
        break;
      default:
        s_tile<MR, 4>(qb, dhp, kb, ldp, S + j0, ldS);
    }
  }
  // softmax per row: P = bf16(2^(t - m)), inv = 1 / sum P
  float inv[MR];
  for (int i = 0; i < MR; ++i) {
    const int64_t lim = d.causal ? std::min(nk, n + i + 1) : nk;
    inv[i] = softmax_row_bf16(d, S + i * ldS, P + i * ldP, lim, kr);
  }
  // O = P V over the key pairs any row sees, 64 channels at a time (dhp / 16 groups, an even
  // number); no key: O = 0
  const int64_t pairs = (maxlim + 1) / 2;
  const int64_t groups = dhp / 16;
  float* orow = d.ob ? nullptr : o + (b * d.Nq + n) * d.ldo + h * d.dh;
  uint16_t* obrow = d.ob ? d.ob + (b * d.Nq + n) * d.ldob + h * d.dh : nullptr;
  if (kr == 0) {
    for (int i = 0; i < MR; ++i)
      if (obrow)
        std::fill(obrow + i * d.ldob, obrow + i * d.ldob + d.dh, uint16_t(0));
      else
        std::fill(orow + i * d.ldo, orow + i * d.ldo + d.dh, 0.f);
    return;
  }
  int64_t g0 = 0;
  for (; g0 + 4 <= groups; g0 += 4)
    o_tile<MR, 4>(P, ldP, s.vv.data(), dhp, g0, pairs, inv, orow, d.ldo, d.dh, obrow, d.ldob);
  if (g0 < groups)
    o_tile<MR, 2>(P, ldP, s.vv.data(), dhp, g0, pairs, inv, orow, d.ldo, d.dh, obrow, d.ldob);
}

// rows<rem>(args) for the last rem < kMR rows (none when rem is 0), unrolled at compile time.
template <int MR, class... Args>
void rows_upto(int64_t rem, Args&... args) {
  if constexpr (MR >= 1) {
    if (rem == MR) return rows<MR>(args...);
    rows_upto<MR - 1>(rem, args...);
  }
}

// Rows [n0, n1) of item b, head h (scratch prepared).
void task(const AttnDesc& d, const float* q, const float* k, const float* v, float* o,
          const int32_t* kv_valid, int64_t b, int64_t h, int64_t n0, int64_t n1) {
  Scratch& s = scratch();
  const int64_t nk = pack_head(d, k, v, kv_valid, b, h, s, Layout::rows);
  const int64_t nkp = round_up(nk, 32), dhp = round_up(d.dh, 32);
  pack_q(d, q, b, h, n0, n1 - n0, n1 - n0, dhp, s.qb.data());  // the task's rows, in one stream
  int64_t n = n0;
  for (; n + kMR <= n1; n += kMR) rows<kMR>(d, o, b, h, n0, n, nk, nkp, dhp, s);
  rows_upto<kMR - 1>(n1 - n, d, o, b, h, n0, n, nk, nkp, dhp, s);
}
}  // namespace

void bf16_attention_6x4v_avx512bf16(const AttnDesc& d, const float* q, const float* k,
                                    const float* v, float* o, const int32_t* kv_valid) {
  run_tasks(
      d, kMR, [&] { scratch().prepare(d, kMR, d.Nq); },
      [&](int64_t b, int64_t h, int64_t n0, int64_t n1) {
        task(d, q, k, v, o, kv_valid, b, h, n0, n1);
      },
      [] {});
}

}  // namespace tmo::k::detail
