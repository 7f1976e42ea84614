// Attention templated on the xsimd architecture: flash-attention style blocking.
// For one (item b, head h, rows n0..n1) task, K^T (dh x Nkp, zero-padded) and V (Nk x dhp,
// zero-padded) are packed once into thread-local scratch. The logits are kept in base 2:
// q is scaled by scale * log2(e), so that exp(scale q.k - c) = 2^(S - c log2(e)). Then per
// tile of MR query rows and per block of KB = 64 keys:
//   S[i][j]  = (scale log2(e) q[n0+i]) . k[j0+j]    (Tile microkernel, q broadcast, K^T rows)
//   masked:  S = -inf for keys j >= lim_i (kv_valid, causal; only in a row's last block)
//   P[i][j]  = 2^(S[i][j] - m_i);  L_i += P[i][.] (lane-wise);  O_i += P V
// The offset m_i need not be the running maximum, only >= it minus kSlack (so P <= 2^kSlack,
// far from overflow; softmax is invariant to it): it is raised to the maximum only when a
// block holds an S > m_i + kSlack, and then L_i, z_i and O_i are scaled by
// alpha = 2^(m_old - m_new). That check is one compare per row and block, not a horizontal
// maximum, an exp and a rescale of O each time.
// Start: m = -inf, z = 0, L = 0, O = 0 — or, with zero_attn, the extra zero logit: m = 0,
// z = 2^0 = 1 (its weight), O = 0 (its value is zero). Finally l = hadd(L) + z, o = O / l
// (0 if l = 0: a row whose keys are all masked and no zero key).
#pragma once
#include <algorithm>
#include <cmath>
#include <omp.h>
#include <vector>
#include "kernels/scratch.h"
#include "kernels/simd.h"

#include "kernels/gemm_impl.h"
#include "kernels/parallel.h"

namespace tmo::k::detail {

constexpr int64_t kKeyBlock = 64;
constexpr float kSlack = 8.f;  // P <= 2^kSlack before m is raised (see above)
struct AttnScratch {
  std::vector<float> kt, vp, s, o, q;
  // Grows only: after the first call with the largest shape, no allocation.
  static void fit(std::vector<float>& v, size_t n) { ::tmo::k::detail::grow_scratch(v, n); }
};

template <class A, int NVmax>
struct Attn {
  using B = xsimd::batch<float, A>;
  using I = xsimd::batch<int32_t, A>;
  static constexpr int64_t W = B::size;

  // acc(c, ldc: MR x cols) (+)= a(MR x K) b(K x cols), cols a multiple of W, chunks of NVmax.
  template <int MR, int NV>
  static void chunk(bool accumulate, int64_t K, const float* a, int64_t lda, const float* b,
                    int64_t ldb, float* c, int64_t ldc) {
    Tile<A, MR, NV> t;
    if (accumulate) {
      t.load(c, ldc);
      t.fma(K, a, lda, b, ldb);
    } else {
      t.mul(K, a, lda, b, ldb);
    }
    t.store_raw(c, ldc);
  }
  template <int MR>
  static void product(bool accumulate, int64_t K, const float* a, int64_t lda, const float* b,
                      int64_t ldb, float* c, int64_t ldc, int64_t cols) {
    int64_t c0 = 0;
    for (; c0 + NVmax * W <= cols; c0 += NVmax * W)
      chunk<MR, NVmax>(accumulate, K, a, lda, b + c0, ldb, c + c0, ldc);
    switch ((cols - c0) / W) {  // the rest: fewer than NVmax vectors
      case 1:
        chunk<MR, 1>(accumulate, K, a, lda, b + c0, ldb, c + c0, ldc);
        break;
      case 2:
        if constexpr (NVmax > 2) chunk<MR, 2>(accumulate, K, a, lda, b + c0, ldb, c + c0, ldc);
        break;
      case 3:
        if constexpr (NVmax > 3) chunk<MR, 3>(accumulate, K, a, lda, b + c0, ldb, c + c0, ldc);
        break;
      default:
        break;
    }
  }

  // p[idx[0]], ..., p[idx[W-1]] (xsimd 8's AVX-512 gather inserts lane by lane)
  static B gather(const float* p, I idx) {
#if defined(__AVX512F__)
    if constexpr (W == 16) return _mm512_i32gather_ps(idx, p, 4);
#endif
    return B::gather(p, idx);
  }

  // MR query rows n..n+MR-1 of item b, head h.
  template <int MR>
  static void rows(const AttnDesc& d, const float* q, const float* v, int64_t ldv, float* o,
                   int64_t b, int64_t h, int64_t n, int64_t nk, int64_t dhp, AttnScratch& s) {
    const int64_t dh = d.dh, Nkp = (nk + kKeyBlock - 1) / kKeyBlock * kKeyBlock;
    int64_t lim[MR], maxlim = 0;
    float m[MR], z[MR];
    B L[MR];
    for (int i = 0; i < MR; ++i) {
      lim[i] = d.causal ? std::min(nk, n + i + 1) : nk;
      maxlim = std::max(maxlim, lim[i]);
      m[i] = d.zero_attn ? 0.f : -INFINITY;
      z[i] = d.zero_attn ? 1.f : 0.f;
      L[i] = B(0.f);
    }
    float* O = s.o.data();
    float* S = s.s.data();
    float* Q = s.q.data();  // scale log2(e) q rows, contiguous (dh apart)
    const float qs = d.scale * kLog2e;
    // the next tile's q rows and this tile's o rows: strided rows of big buffers, which the
    // hardware prefetcher does not fetch ahead (the q loads stalled the tile's start)
    for (int i = 0; i < MR; ++i) {
      const float* qn = q + (b * d.Nq + std::min(n + MR + i, d.Nq - 1)) * d.ldq + h * dh;
      float* orow = o + (b * d.Nq + n + i) * d.ldo + h * dh;
      for (int64_t c = 0; c < dh; c += 16) {
        __builtin_prefetch(qn + c);
        __builtin_prefetch(orow + c, 1);
      }
    }
    for (int i = 0; i < MR; ++i) {
      const float* qr = q + (b * d.Nq + n + i) * d.ldq + h * dh;
      for (int64_t c = 0; c < dh; ++c) Q[i * dh + c] = qr[c] * qs;
    }
    for (int64_t j0 = 0; j0 < maxlim; j0 += kKeyBlock) {
      const int64_t kb = std::min(kKeyBlock, maxlim - j0), kc = (kb + W - 1) / W * W;
      product<MR>(false, dh, Q, dh, s.kt.data() + j0, Nkp, S, kKeyBlock, kc);
      for (int i = 0; i < MR; ++i) {
        float* si = S + i * kKeyBlock;
        const int64_t valid = std::max<int64_t>(0, std::min(kc, lim[i] - j0));
        for (int64_t j = valid; j < kc; ++j) si[j] = -INFINITY;
        B vm = B::load_unaligned(si);
        for (int64_t j = W; j < kc; j += W) vm = xsimd::max(vm, B::load_unaligned(si + j));
        // raise m only if some S > m + kSlack (rare: mostly in a row's first block)
        if (xsimd::any(vm > B(m[i] + kSlack))) {
          const float mnew = std::max(m[i], hmax<A>(vm));
          const float alpha = std::exp2(m[i] - mnew);  // 0 from m = -inf (all still 0)
          L[i] *= B(alpha);
          z[i] *= alpha;
          m[i] = mnew;
          const B ba(alpha);
          for (int64_t c = 0; c < dhp && j0 > 0; c += W)  // (O is written by block 0)
            (B::load_unaligned(O + i * dhp + c) * ba).store_unaligned(O + i * dhp + c);
        }
        if (m[i] == -INFINITY) {  // nothing unmasked yet: P = 0
          std::fill(si, si + kc, 0.f);
          continue;
        }
        // P = 2^(S - m), L += P
        const B bm(m[i]);
        B sum = L[i];
        for (int64_t j = 0; j < kc; j += W) {
          const B p = exp2_flush<A>(B::load_unaligned(si + j) - bm);
          p.store_unaligned(si + j);
          sum += p;
        }
        L[i] = sum;
      }
      // O = P V in block 0 (O starts at 0), O += P V after
      product<MR>(j0 > 0, kb, S, kKeyBlock, v + j0 * ldv, ldv, O, dhp, dhp);
    }
    if (maxlim == 0) std::fill(O, O + MR * dhp, 0.f);  // no key at all
    for (int i = 0; i < MR; ++i) {
      const float l = xsimd::hadd(L[i]) + z[i];
      const float inv = l > 0.f ? 1.f / l : 0.f;
      float* orow = o + (b * d.Nq + n + i) * d.ldo + h * dh;
      for (int64_t c = 0; c < dh; ++c) orow[c] = O[i * dhp + c] * inv;
    }
  }

  // rows<rem>(args) for the last rem <= MR0 rows (none when rem is 0), unrolled at compile time.
  template <int MR0, class... Args>
  static void rows_upto(int64_t rem, Args&... args) {
    if constexpr (MR0 >= 1) {
      if (rem == MR0) return rows<MR0>(args...);
      rows_upto<MR0 - 1>(rem, args...);
    }
  }

  static AttnScratch& scratch() {
    static thread_local AttnScratch s;
    return s;
  }
  // Sizes the calling thread's scratch for any item of d (so that no later call allocates,
  // whichever tasks the thread happens to get).
  static void prepare(const AttnDesc& d) {
    AttnScratch& s = scratch();
    const int64_t Nkp = (d.Nk + kKeyBlock - 1) / kKeyBlock * kKeyBlock;
    const int64_t dhp = (d.dh + W - 1) / W * W;
    AttnScratch::fit(s.kt, size_t(d.dh * Nkp));
    AttnScratch::fit(s.vp, size_t(d.Nk * dhp));
    AttnScratch::fit(s.s, size_t(6 * kKeyBlock));
    AttnScratch::fit(s.o, size_t(6 * dhp));
    AttnScratch::fit(s.q, size_t(6 * d.dh));
  }

  // Rows [n0, n1) of item b, head h (scratch prepared).
  static void task(const AttnDesc& d, const float* q, const float* k, const float* v, float* o,
                   const int32_t* kv_valid, int64_t b, int64_t h, int64_t n0, int64_t n1) {
    AttnScratch& s = scratch();
    const int64_t dh = d.dh;
    const int64_t nk = kv_valid ? std::clamp<int64_t>(kv_valid[b], 0, d.Nk) : d.Nk;
    const int64_t Nkp = (nk + kKeyBlock - 1) / kKeyBlock * kKeyBlock;
    const int64_t dhp = (dh + W - 1) / W * W;
    // K^T[c][m] = k[b, m, h*dh + c], zero for nk <= m < Nkp: W keys at a time, one gather
    // per c (a scalar transpose stores with stride Nkp, and its loads stall behind them)
    const float* kb = k + b * d.Nk * d.ldk + h * dh;
    float* kt = s.kt.data();
    alignas(64) int32_t idx[W];
    for (int64_t w = 0; w < W; ++w) idx[w] = int32_t(w * d.ldk);
    const I vidx = I::load_aligned(idx);
    int64_t m = 0;
    for (; m + W <= nk; m += W) {
      for (int64_t r = m + W; r < std::min(nk, m + 2 * W); ++r)  // the next group's rows
        for (int64_t c = 0; c < dh; c += 16) __builtin_prefetch(kb + r * d.ldk + c);
      for (int64_t c = 0; c < dh; ++c)
        gather(kb + m * d.ldk + c, vidx).store_unaligned(kt + c * Nkp + m);
    }
    for (; m < nk; ++m)
      for (int64_t c = 0; c < dh; ++c) kt[c * Nkp + m] = kb[m * d.ldk + c];
    for (int64_t c = 0; c < dh && nk < Nkp; ++c)
      std::fill(kt + c * Nkp + nk, kt + (c + 1) * Nkp, 0.f);
    // V rows copied contiguous (and zero-padded to dhp): the originals are strided slices
    // whose rows would each sit on their own page
    AttnScratch::fit(s.vp, size_t(std::max<int64_t>(nk, 1) * dhp));
    const float* vsrc = v + b * d.Nk * d.ldv + h * dh;
    for (int64_t j = 0; j < nk; ++j) {
      for (int64_t c = 0; c < dh && j + 8 < nk; c += 16)
        __builtin_prefetch(vsrc + (j + 8) * d.ldv + c);
      std::copy(vsrc + j * d.ldv, vsrc + j * d.ldv + dh, s.vp.data() + j * dhp);
      if (dhp > dh) std::fill(s.vp.data() + j * dhp + dh, s.vp.data() + (j + 1) * dhp, 0.f);
    }
    const float* vb = s.vp.data();
    const int64_t ldv = dhp;
    int64_t n = n0;
    for (; n + 6 <= n1; n += 6) rows<6>(d, q, vb, ldv, o, b, h, n, nk, dhp, s);
    rows_upto<5>(n1 - n, d, q, vb, ldv, o, b, h, n, nk, dhp, s);
  }
};

// Tasks (b, h, chunk of query rows), enough chunks to keep every thread busy.
template <class A, int NVmax>
void attention_run(const AttnDesc& d, const float* q, const float* k, const float* v, float* o,
                   const int32_t* kv_valid, int threads) {
  const int64_t bh = d.B * d.H;
  int64_t chunks = std::max<int64_t>(1, (4 * threads + bh - 1) / bh);
  chunks = std::min(chunks, (d.Nq + 5) / 6);
  const int64_t rows = (d.Nq + chunks - 1) / chunks;
  const int64_t step = (rows + 5) / 6 * 6;
  chunks = (d.Nq + step - 1) / step;
  const int64_t tasks = bh * chunks;
  // every thread sizes its scratch first: later calls allocate nothing, whichever tasks
  // the dynamic schedule gives it
  parallel_team(threads > 1 && tasks > 1, [&](int, int) {
    Attn<A, NVmax>::prepare(d);
    team_for_dynamic(tasks, [&](int64_t t) {
      const int64_t b = t / (d.H * chunks), h = (t / chunks) % d.H, c = t % chunks;
      Attn<A, NVmax>::task(d, q, k, v, o, kv_valid, b, h, c * step, std::min(d.Nq, (c + 1) * step));
    });
  });
}

}  // namespace tmo::k::detail
