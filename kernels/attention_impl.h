// Attention templated on the xsimd architecture: flash-attention style blocking.
// For one (item b, head h, rows n0..n1) task, K^T (dh x Nkp, zero-padded) and, if dh is not
// a multiple of the vector width, V (Nk x dhp) are packed once into thread-local scratch.
// Then per tile of MR query rows and per block of KB = 64 keys:
//   S[i][j]  = (scale q[n0+i]) . k[j0+j]           (Tile microkernel, q broadcast, K^T rows)
//   masked:  S = -inf for keys j >= lim_i (kv_valid, causal)
//   m_i'     = max(m_i, max_j S[i][j]);  alpha = exp(m_i - m_i')
//   P[i][j]  = exp(S[i][j] - m_i');  l_i = alpha l_i + sum_j P[i][j];  O_i = alpha O_i + P V
// starting from m = -inf, l = 0, O = 0 — or, with zero_attn, from the extra zero logit:
// m = 0, l = exp(0) = 1, O = 0 (its value is zero). Finally o = O / l (0 if l = 0: a row
// whose keys are all masked and no zero key).
#pragma once
#include <algorithm>
#include <cmath>
#include <omp.h>
#include <vector>
#include "kernels/simd.h"

#include "kernels/gemm_impl.h"
#include "kernels/parallel.h"

namespace tmo::k::detail {

constexpr int64_t kKeyBlock = 64;

struct AttnScratch {
  std::vector<float> kt, vp, s, o, q;
  // Grows only: after the first call with the largest shape, no allocation.
  static void fit(std::vector<float>& v, size_t n) {
    if (v.size() < n) v.resize(n);
  }
};

template <class A, int NVmax>
struct Attn {
  using B = xsimd::batch<float, A>;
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

  // MR query rows n..n+MR-1 of item b, head h.
  template <int MR>
  static void rows(const AttnDesc& d, const float* q, const float* v, int64_t ldv, float* o,
                   int64_t b, int64_t h, int64_t n, int64_t nk, int64_t dhp, AttnScratch& s) {
    const int64_t dh = d.dh, Nkp = (nk + kKeyBlock - 1) / kKeyBlock * kKeyBlock;
    int64_t lim[MR], maxlim = 0;
    float m[MR], l[MR];
    for (int i = 0; i < MR; ++i) {
      lim[i] = d.causal ? std::min(nk, n + i + 1) : nk;
      maxlim = std::max(maxlim, lim[i]);
      m[i] = d.zero_attn ? 0.f : -INFINITY;
      l[i] = d.zero_attn ? 1.f : 0.f;
    }
    float* O = s.o.data();
    float* S = s.s.data();
    float* Q = s.q.data();  // scale * q rows, contiguous (dh apart)
    std::fill(O, O + MR * dhp, 0.f);
    for (int i = 0; i < MR; ++i) {
      const float* qr = q + (b * d.Nq + n + i) * d.ldq + h * dh;
      for (int64_t c = 0; c < dh; ++c) Q[i * dh + c] = qr[c] * d.scale;
    }
    for (int64_t j0 = 0; j0 < maxlim; j0 += kKeyBlock) {
      const int64_t kb = std::min(kKeyBlock, maxlim - j0), kc = (kb + W - 1) / W * W;
      product<MR>(false, dh, Q, dh, s.kt.data() + j0, Nkp, S, kKeyBlock, kc);
      for (int i = 0; i < MR; ++i) {
        float* si = S + i * kKeyBlock;
        const int64_t valid = std::max<int64_t>(0, std::min(kc, lim[i] - j0));
        for (int64_t j = valid; j < kc; ++j) si[j] = -INFINITY;
        B vm(-INFINITY);
        for (int64_t j = 0; j < kc; j += W) vm = xsimd::max(vm, B::load_unaligned(si + j));
        const float mnew = std::max(m[i], hmax<A>(vm));
        if (mnew == -INFINITY) {  // nothing unmasked yet: P = 0
          std::fill(si, si + kc, 0.f);
          continue;
        }
        const float alpha = mnew == m[i] ? 1.f : std::exp(m[i] - mnew);
        const B bm(mnew);
        B sum(0.f);
        for (int64_t j = 0; j < kc; j += W) {
          const B p = xsimd::exp(B::load_unaligned(si + j) - bm);
          p.store_unaligned(si + j);
          sum += p;
        }
        l[i] = l[i] * alpha + xsimd::hadd(sum);
        m[i] = mnew;
        if (alpha != 1.f) {
          const B ba(alpha);
          for (int64_t c = 0; c < dhp; c += W)
            (B::load_unaligned(O + i * dhp + c) * ba).store_unaligned(O + i * dhp + c);
        }
      }
      product<MR>(true, kb, S, kKeyBlock, v + j0 * ldv, ldv, O, dhp, dhp);
    }
    for (int i = 0; i < MR; ++i) {
      const float inv = l[i] > 0.f ? 1.f / l[i] : 0.f;
      float* orow = o + (b * d.Nq + n + i) * d.ldo + h * dh;
      for (int64_t c = 0; c < dh; ++c) orow[c] = O[i * dhp + c] * inv;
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
    // K^T[c][m] = k[b, m, h*dh + c], zero for m >= nk
    for (int64_t c = 0; c < dh; ++c)
      std::fill(s.kt.data() + c * Nkp + nk, s.kt.data() + (c + 1) * Nkp, 0.f);
    for (int64_t m = 0; m < nk; ++m) {
      const float* kr = k + (b * d.Nk + m) * d.ldk + h * dh;
      for (int64_t c = 0; c < dh; ++c) s.kt[c * Nkp + m] = kr[c];
    }
    // V rows copied contiguous (and zero-padded to dhp): the originals are strided slices
    // whose rows would each sit on their own page
    AttnScratch::fit(s.vp, size_t(std::max<int64_t>(nk, 1) * dhp));
    const float* vsrc = v + b * d.Nk * d.ldv + h * dh;
    for (int64_t m = 0; m < nk; ++m) {
      std::copy(vsrc + m * d.ldv, vsrc + m * d.ldv + dh, s.vp.data() + m * dhp);
      std::fill(s.vp.data() + m * dhp + dh, s.vp.data() + (m + 1) * dhp, 0.f);
    }
    const float* vb = s.vp.data();
    const int64_t ldv = dhp;
    int64_t n = n0;
    for (; n + 6 <= n1; n += 6) rows<6>(d, q, vb, ldv, o, b, h, n, nk, dhp, s);
    switch (n1 - n) {
      case 5:
        rows<5>(d, q, vb, ldv, o, b, h, n, nk, dhp, s);
        break;
      case 4:
        rows<4>(d, q, vb, ldv, o, b, h, n, nk, dhp, s);
        break;
      case 3:
        rows<3>(d, q, vb, ldv, o, b, h, n, nk, dhp, s);
        break;
      case 2:
        rows<2>(d, q, vb, ldv, o, b, h, n, nk, dhp, s);
        break;
      case 1:
        rows<1>(d, q, vb, ldv, o, b, h, n, nk, dhp, s);
        break;
      default:
        break;
    }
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
