// Internal, for the bf16 attention kernels only (attention.amx.cpp, attention_bf16.avx512.cpp;
// both built with AVX512-BF16): what they share, so that both compute the same thing
// (kernels.h, AttnDesc::bf16) and differ only in how the two products run.
// Per task (item b, head h, query rows n0..n1): K and V of the head are rounded to bf16
// (nearest even) and packed once into thread-local scratch, as pairs of bf16 in a dword, in
// the layout each kernel's product reads (nkp = valid keys rounded up to 32, dhp = dh rounded
// up to 32, zero pads):
//   Kv[pair][key] = (k[key][2 pair], k[key][2 pair + 1])           (S = Q K^T)
//   Vv[pair][c]   = (v[2 pair][c], v[2 pair + 1][c])                 (O = P V)
// in one of two layouts:
//   Layout::tiles (AMX): 16 x 16 dword tiles, per 16 keys and 32 channels for Kv, per 32 keys
//       and 16 channels for Vv:
//       Kv at kv + ((key / 16) chunks + pair / 16) 512 + (pair % 16) 32 + 2 (key % 16)
//       Vv at vv + ((pair / 16) groups + c / 16) 512 + (pair % 16) 32 + 2 (c % 16)
//   Layout::rows (VDPBF16PS): a pair's dwords in one run, so that each step of a product
//       reads consecutive bytes and the whole operand streams from L2 in order. Kv per block
//       of 64 keys (the last may hold 32: nb keys), Vv as one row of dhp dwords per key pair:
//       Kv at kv + (key / 64) 64 dhp + pair 2 nb + 2 (key % 64)
//       Vv at vv + pair 2 dhp + 2 c
// (chunks = dhp / 32, groups = dhp / 16). Then per block of query rows:
//   Qb  = bf16(q rows) (rows x dhp), S = Qb Kv in f32 over the keys any row may see,
//   per row i, in f32 (base-2 logits, t = S scale log2(e)): m_i = max over the row's
//         unmasked keys of t (and 0 with zero_attn), P = 2^(t - m_i) (0 for masked keys),
//         rounded to bf16; l_i = sum of the rounded P (+ 2^-m_i, the zero key's weight)
//   O   = P Vv, o = O / l_i (0 if l_i = 0: every key masked and no zero key).
// Two passes over a row's logits (the true maximum first) rather than the f32 kernel's
// online rescaling: the keys of these models fit in L2. Normalising by the sum of the rounded
// weights makes o an exact convex combination of the bf16 values of v (up to float32 sums).
#pragma once
#include <immintrin.h>
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <cstdint>
#include <vector>

#include "kernels/attention_impl.h"
#include "kernels/avx512_mask.h"
#include "kernels/parallel.h"
#include "kernels/scratch.h"

namespace tmo::k::detail {

namespace bf16attn {

inline int64_t round_up(int64_t x, int64_t m) { return (x + m - 1) / m * m; }

// x[0..n) (n <= 32; the rest zero) rounded to 32 bf16, in order.
inline __m512i bf16x32(const float* x, int64_t n) {
  const __m512 lo = _mm512_maskz_loadu_ps(first_lanes(n), x);
  const __m512 hi = _mm512_maskz_loadu_ps(first_lanes(n - 16), x + 16);
  return (__m512i)_mm512_cvtne2ps_pbh(hi, lo);  // [lo | hi]
}

// A kernel's thread-local scratch, for query blocks of up to `rows` rows.
struct Scratch {
  std::vector<uint16_t> kv, vv, qb, p;
  std::vector<float> s;
  template <class T>
  static void fit(std::vector<T>& v, size_t n) {
    ::tmo::k::detail::grow_scratch(v, n);
  }
  // Sized for any task of d (blocks of `rows` query rows, Qb for q_rows of them at once):
  // later calls allocate nothing.
  void prepare(const AttnDesc& d, int64_t rows, int64_t q_rows) {
    const size_t nkp = size_t(round_up(d.Nk, 32)), dhp = size_t(round_up(d.dh, 32));
    fit(kv, nkp * dhp);
    fit(vv, nkp * dhp);
    fit(qb, size_t(q_rows) * dhp);
    fit(p, size_t(rows) * nkp);
    fit(s, size_t(rows) * nkp);
  }
};

// The calling thread's scratch, one for both kernels (it only grows).
inline Scratch& scratch() {
  static thread_local Scratch s;
  return s;
}

// r[d] = column d of the 16 x 16 dwords r (in place).
inline void transpose16(__m512i r[16]) {
  __m512i t[16];
  for (int i = 0; i < 8; ++i) {  // per 128-bit lane L: rows 2i, 2i+1 at columns 4L..4L+3
    t[2 * i] = _mm512_unpacklo_epi32(r[2 * i], r[2 * i + 1]);
    t[2 * i + 1] = _mm512_unpackhi_epi32(r[2 * i], r[2 * i + 1]);
  }
  for (int i = 0; i < 4; ++i) {  // r[4i + c] lane L: rows 4i..4i+3 at column 4L + c
    r[4 * i] = _mm512_unpacklo_epi64(t[4 * i], t[4 * i + 2]);
    r[4 * i + 1] = _mm512_unpackhi_epi64(t[4 * i], t[4 * i + 2]);
    r[4 * i + 2] = _mm512_unpacklo_epi64(t[4 * i + 1], t[4 * i + 3]);
    r[4 * i + 3] = _mm512_unpackhi_epi64(t[4 * i + 1], t[4 * i + 3]);
  }
  for (int c = 0; c < 4; ++c) {  // 4 x 4 transpose of the lanes of r[c], r[4+c], r[8+c], r[12+c]
    const __m512i v0 = _mm512_shuffle_i32x4(r[c], r[4 + c], 0x44);
    const __m512i v1 = _mm512_shuffle_i32x4(r[c], r[4 + c], 0xee);
    const __m512i v2 = _mm512_shuffle_i32x4(r[8 + c], r[12 + c], 0x44);
    const __m512i v3 = _mm512_shuffle_i32x4(r[8 + c], r[12 + c], 0xee);
    t[c] = _mm512_shuffle_i32x4(v0, v2, 0x88);
    t[4 + c] = _mm512_shuffle_i32x4(v0, v2, 0xdd);
    t[8 + c] = _mm512_shuffle_i32x4(v1, v3, 0x88);
    t[12 + c] = _mm512_shuffle_i32x4(v1, v3, 0xdd);
  }
  for (int i = 0; i < 16; ++i) r[i] = t[i];
}

enum class Layout { tiles, rows };

// Kv (layout above) from nk key rows (ld ldk), keys nk..nkp-1 zero: per 16 keys and 32
// channels, the keys' 16 dwords (channel pairs) transposed in registers.
inline void pack_k(const float* k, int64_t ldk, int64_t nk, int64_t nkp, int64_t dh, int64_t dhp,
                   uint16_t* kv, Layout layout) {
  const int64_t chunks = dhp / 32;
  __m512i r[16];
  for (int64_t g = 0; g < nkp / 16; ++g)
    for (int64_t c = 0; c < chunks; ++c) {
      for (int64_t i = 0; i < 16; ++i) {
        const int64_t key = g * 16 + i;
        // the rows lie ldk apart (a slice of the fused QKV rows): fetch the next group's ahead
        if (key + 16 < nk)
          for (int64_t x = c * 32; x < std::min(dh, c * 32 + 32); x += 16)
            __builtin_prefetch(k + (key + 16) * ldk + x);
        r[i] = key < nk ? bf16x32(k + key * ldk + c * 32, dh - c * 32) : _mm512_setzero_si512();
      }
      transpose16(r);
      if (layout == Layout::tiles) {
        uint16_t* tile = kv + (g * chunks + c) * 512;
        for (int i = 0; i < 16; ++i) _mm512_storeu_si512(tile + i * 32, r[i]);
      } else {
        const int64_t blk = g / 4, nb = std::min<int64_t>(64, nkp - blk * 64);
        uint16_t* row = kv + blk * 64 * dhp + (c * 16) * 2 * nb + (g % 4) * 32;
        for (int i = 0; i < 16; ++i) _mm512_storeu_si512(row + i * 2 * nb, r[i]);
      }
    }
}

// Vv (layout above) from nk value rows (ld ldv), keys nk..nkp-1 zero.
inline void pack_v(const float* v, int64_t ldv, int64_t nk, int64_t nkp, int64_t dh, int64_t dhp,
                   uint16_t* vv, Layout layout) {
  const int64_t groups = dhp / 16;
  // [a0..a15 | b0..b15] -> a0 b0 a1 b1 ...
  alignas(64) int16_t ix[32];
  for (int i = 0; i < 16; ++i) {
    ix[2 * i] = int16_t(i);
    ix[2 * i + 1] = int16_t(16 + i);
  }
  const __m512i interleave = _mm512_load_si512(ix);
  const bool tiles = layout == Layout::tiles;
  for (int64_t p = 0; p < nkp / 2; ++p) {
    const float* a = 2 * p < nk ? v + 2 * p * ldv : nullptr;
    const float* b = 2 * p + 1 < nk ? v + (2 * p + 1) * ldv : nullptr;
    uint16_t* base = tiles ? vv + (p / 16) * groups * 512 + (p % 16) * 32 : vv + p * 2 * dhp;
    for (int64_t r = 2 * p + 8; r < std::min(2 * p + 10, nk); ++r)  // rows ldv apart: fetch ahead
      for (int64_t c = 0; c < dh; c += 16) __builtin_prefetch(v + r * ldv + c);
    for (int64_t g = 0; g < groups; ++g) {
      const __mmask16 m = first_lanes(dh - g * 16);
      const __m512 lo = a ? _mm512_maskz_loadu_ps(m, a + g * 16) : _mm512_setzero_ps();
      const __m512 hi = b ? _mm512_maskz_loadu_ps(m, b + g * 16) : _mm512_setzero_ps();
      const __m512i x = _mm512_permutexvar_epi16(interleave, (__m512i)_mm512_cvtne2ps_pbh(hi, lo));
      _mm512_storeu_si512(base + g * (tiles ? 512 : 32), x);
    }
  }
}

// Packs Kv and Vv of item b, head h into s; returns nk (the item's valid keys).
inline int64_t pack_head(const AttnDesc& d, const float* k, const float* v, const int32_t* kv_valid,
                         int64_t b, int64_t h, Scratch& s, Layout layout) {
  const int64_t nk = kv_valid ? std::clamp<int64_t>(kv_valid[b], 0, d.Nk) : d.Nk;
  const int64_t nkp = round_up(nk, 32), dhp = round_up(d.dh, 32);
  pack_k(k + b * d.Nk * d.ldk + h * d.dh, d.ldk, nk, nkp, d.dh, dhp, s.kv.data(), layout);
  pack_v(v + b * d.Nk * d.ldv + h * d.dh, d.ldv, nk, nkp, d.dh, dhp, s.vv.data(), layout);
  return nk;
}

// Qb rows [0, rows) of the block at query row n (rows_out >= rows rows written; the rest zero).
inline void pack_q(const AttnDesc& d, const float* q, int64_t b, int64_t h, int64_t n, int64_t rows,
                   int64_t rows_out, int64_t dhp, uint16_t* qb) {
  const int64_t chunks = dhp / 32;
  for (int64_t i = 0; i < rows_out; ++i) {
    const float* qr = i < rows ? q + (b * d.Nq + n + i) * d.ldq + h * d.dh : nullptr;
    if (i + 8 < rows)  // the rows lie ldq apart (a slice of the fused QKV rows): fetch ahead
      for (int64_t c = 0; c < d.dh; c += 16) __builtin_prefetch(qr + 8 * d.ldq + c);
    for (int64_t c = 0; c < chunks; ++c)
      _mm512_storeu_si512(qb + i * dhp + c * 32,
                          qr ? bf16x32(qr + c * 32, d.dh - c * 32) : _mm512_setzero_si512());
  }
}

// One row's softmax weights: from its logits sr (keys 0..kr-1, kr a multiple of 32, lim of
// them unmasked), P = bf16(2^(t - m)) into pr[0..kr) (0 past lim); returns 1 / l (0 if l = 0).
inline float softmax_row_bf16(const AttnDesc& d, const float* sr, uint16_t* pr, int64_t lim,
                              int64_t kr) {
  using A = xsimd::avx512f;
  using V = xsimd::batch<float, A>;
  const float qs = d.scale * kLog2e;
  const __m512 ninf = _mm512_set1_ps(-INFINITY), vqs = _mm512_set1_ps(qs);
  const __m512bh ones = (__m512bh)_mm512_set1_epi16(0x3f80);  // bf16 1.0
  // m = max over the unmasked keys of t = S qs (qs < 0: from the minimum of S)
  __m512 vm = qs >= 0 ? ninf : _mm512_set1_ps(INFINITY);
  int64_t j = 0;
  if (qs >= 0) {
    for (; j + 16 <= lim; j += 16) vm = _mm512_max_ps(vm, _mm512_loadu_ps(sr + j));
    if (j < lim) vm = _mm512_max_ps(vm, _mm512_mask_loadu_ps(ninf, first_lanes(lim - j), sr + j));
  } else {
    const __m512 pinf = _mm512_set1_ps(INFINITY);
    for (; j + 16 <= lim; j += 16) vm = _mm512_min_ps(vm, _mm512_loadu_ps(sr + j));
    if (j < lim) vm = _mm512_min_ps(vm, _mm512_mask_loadu_ps(pinf, first_lanes(lim - j), sr + j));
  }
  float m =
      lim > 0 ? (qs >= 0 ? _mm512_reduce_max_ps(vm) : _mm512_reduce_min_ps(vm)) * qs : -INFINITY;
  if (d.zero_attn) m = std::max(m, 0.f);
  if (m == -INFINITY) {  // no key at all: P = 0, o = 0
    std::fill(pr, pr + kr, uint16_t(0));
    return 0.f;
  }
  // P = bf16(2^(t - m)); L += the rounded P (pairs times bf16 1.0: exact products)
  const __m512 vnm = _mm512_set1_ps(-m);
  __m512 L = _mm512_setzero_ps();
  for (j = 0; j + 32 <= lim; j += 32) {
    const V p0 = exp2_flush<A>(V(_mm512_fmadd_ps(_mm512_loadu_ps(sr + j), vqs, vnm)));
    const V p1 = exp2_flush<A>(V(_mm512_fmadd_ps(_mm512_loadu_ps(sr + j + 16), vqs, vnm)));
    const __m512bh pb = _mm512_cvtne2ps_pbh(p1, p0);
    _mm512_storeu_si512(pr + j, (__m512i)pb);
    L = _mm512_dpbf16_ps(L, pb, ones);
  }
  for (; j < kr; j += 32) {  // the last block: keys >= lim masked (P = 0)
    const __m512 x0 = _mm512_fmadd_ps(_mm512_loadu_ps(sr + j), vqs, vnm);
    const __m512 x1 = _mm512_fmadd_ps(_mm512_loadu_ps(sr + j + 16), vqs, vnm);
    const V p0 = exp2_flush<A>(V(_mm512_mask_mov_ps(ninf, first_lanes(lim - j), x0)));
    const V p1 = exp2_flush<A>(V(_mm512_mask_mov_ps(ninf, first_lanes(lim - j - 16), x1)));
    const __m512bh pb = _mm512_cvtne2ps_pbh(p1, p0);
    _mm512_storeu_si512(pr + j, (__m512i)pb);
    L = _mm512_dpbf16_ps(L, pb, ones);
  }
  const float l = _mm512_reduce_add_ps(L) + (d.zero_attn ? std::exp2(-m) : 0.f);
  return l > 0.f ? 1.f / l : 0.f;
}

// Runs task(b, h, n0, n1) over (item, head, chunk of query rows, a multiple of row_block),
// enough chunks to keep every thread busy; setup() first on every thread of the team (sizing
// its scratch, so no later call allocates), teardown() last.
template <class Setup, class Task, class Teardown>
void run_tasks(const AttnDesc& d, int64_t row_block, Setup&& setup, Task&& task,
               Teardown&& teardown) {
  const int threads = omp_get_max_threads();
  const int64_t bh = d.B * d.H;
  int64_t chunks = std::max<int64_t>(1, (4 * threads + bh - 1) / bh);
  chunks = std::min(chunks, (d.Nq + row_block - 1) / row_block);
  const int64_t step = round_up((d.Nq + chunks - 1) / chunks, row_block);
  chunks = (d.Nq + step - 1) / step;
  const int64_t tasks = bh * chunks;
  parallel_team(threads > 1 && tasks > 1, [&](int, int) {
    setup();
    team_for_dynamic(tasks, [&](int64_t t) {
      const int64_t b = t / (d.H * chunks), h = (t / chunks) % d.H, c = t % chunks;
      task(b, h, c * step, std::min(d.Nq, (c + 1) * step));
    });
    teardown();
  });
}

}  // namespace bf16attn
}  // namespace tmo::k::detail
