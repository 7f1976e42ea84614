// Register-blocked matrix-product microkernels templated on the xsimd architecture.
//   tile:     acc[r][j] = sum_k a[r*lda + k] * b[k*ldb + j*W .. +W]     (MR rows x NV vectors)
//   epilogue: Y = act(acc + bias) + R, stored straight to Y (or through a buffer at the
//             right edge, where fewer than NV*W columns are valid).
// Used by the matrix product (b = one packed 64-column weight panel) and by attention
// (b = K^T or V in the thread's scratch).
#pragma once
#include <type_traits>

#include "kernels/simd.h"

#include "kernels/act_simd.h"
#include "kernels/dense_isa.h"

namespace tmo::k::detail {

template <class A, int MR, int NV>
struct Tile {
  using B = xsimd::batch<float, A>;
  static constexpr int W = int(B::size);
  B acc[MR][NV];

  void zero() {
    for (int r = 0; r < MR; ++r)
      for (int j = 0; j < NV; ++j) acc[r][j] = B(0.f);
  }
  void load(const float* c, int64_t ldc) {
    for (int r = 0; r < MR; ++r)
      for (int j = 0; j < NV; ++j) acc[r][j] = B::load_unaligned(c + r * ldc + j * W);
  }
  void store_raw(float* c, int64_t ldc) const {
    for (int r = 0; r < MR; ++r)
      for (int j = 0; j < NV; ++j) acc[r][j].store_unaligned(c + r * ldc + j * W);
  }
  // acc = a (MR x K, K >= 1) * b, from zero (the first step's fma(a, b, +0) is a * b)
  void mul(int64_t K, const float* a, int64_t lda, const float* b, int64_t ldb) {
    if (K < 1) __builtin_unreachable();  // so acc stays in registers (no copy in memory)
    zero();
    fma(K, a, lda, b, ldb);
  }
  // acc += a (MR x K, row stride lda) * b (K x NV*W, row stride ldb)
  void fma(int64_t K, const float* a, int64_t lda, const float* b, int64_t ldb) {
    for (int64_t k = 0; k < K; ++k) {
      B bv[NV];
      for (int j = 0; j < NV; ++j) bv[j] = B::load_unaligned(b + k * ldb + j * W);
      for (int r = 0; r < MR; ++r) {
        const B av(a[r * lda + k]);
        for (int j = 0; j < NV; ++j) acc[r][j] = simd::vfma(av, bv[j], acc[r][j]);
      }
    }
  }
  // y[r][c] = act(acc[r][c] + bias[c]) + R[r][c] for c < ncols (R may be y itself).
  void store(float* y, int64_t ldy, int64_t ncols, const float* bias, Act act, const float* R,
             int64_t ldr) const {
    if (ncols == NV * W) {
      for (int r = 0; r < MR; ++r)
        for (int j = 0; j < NV; ++j) {
          B v = acc[r][j];
          if (bias) v += B::load_unaligned(bias + j * W);
          v = act_vec<A>(v, act);
          if (R) v += B::load_unaligned(R + r * ldr + j * W);
          v.store_unaligned(y + r * ldy + j * W);
        }
      return;
    }
    alignas(64) float buf[NV * W];
    for (int r = 0; r < MR; ++r) {
      for (int j = 0; j < NV; ++j) {
        B v = acc[r][j];
        if (bias) v += B::load_unaligned(bias + j * W);  // bias is padded to whole panels
        act_vec<A>(v, act).store_aligned(buf + j * W);
      }
      for (int64_t c = 0; c < ncols; ++c) y[r * ldy + c] = buf[c] + (R ? R[r * ldr + c] : 0.f);
    }
  }
};

// Rows [m0, m1) x panels [p0, p1) of Y = act(X W^T + bias) + R on f32 panels
// Wp[p][k][kPanel], in one of two K blockings (the sums are in the same order in both, so
// their results are the same bits; which is faster depends on the CPU: gemm_k_chunks()):
// - KC = 0, whole K: a task runs its panels one by one (the panel, K x 64 floats, stays in
//   L2) and for each, every MR-row tile over the whole K (accumulators stay in registers).
// - KC > 0: for each panel, its rows in blocks of kMb; a block goes over K in chunks of KC
//   rows of the panel (128 x 64 floats = 32 KiB, which stays in L1 while every MR-row tile
//   of the block reads it). Between chunks the accumulators wait in acc (kMb x 64 floats on
//   the stack); the epilogue runs after the last chunk.
constexpr int64_t kKc = 128, kMb = 48;
template <class A, int MR, int NV, int64_t KC>
void gemm_f32_panel_rows(const GemmArgs& g, int64_t m0, int64_t m1, int64_t p) {
  constexpr int64_t cols = int64_t(NV) * Tile<A, MR, NV>::W;  // columns one tile covers
  const float* panel = static_cast<const float*>(g.Wp) + p * g.K * kPanel;
  if constexpr (KC == 0) {
    for (int64_t c0 = 0; c0 < kPanel; c0 += cols) {
      const int64_t n0 = p * kPanel + c0;
      if (n0 >= g.N) break;
      const int64_t ncols = g.N - n0 < cols ? g.N - n0 : cols;
      auto tile = [&](auto rows, int64_t m) {
        Tile<A, decltype(rows)::value, NV> t;
        t.mul(g.K, g.X + m * g.ldx, g.ldx, panel + c0, kPanel);
        t.store(g.Y + m * g.ldy + n0, g.ldy, ncols, g.bias + n0, g.act,
                g.R ? g.R + m * g.ldr + n0 : nullptr, g.ldr);
      };
      int64_t m = m0;
      for (; m + MR <= m1; m += MR) tile(std::integral_constant<int, MR>(), m);
      for (; m < m1; ++m) tile(std::integral_constant<int, 1>(), m);  // leftover rows
    }
    return;
  }
  alignas(64) float acc[kMb * cols];
  // one tile of R rows at m: acc (+)= X[m.., kb..kb+kn) panel[kb.., c0..]; epilogue if last
  auto tile = [&](auto rows, int64_t m, int64_t c0, int64_t n0, int64_t ncols, int64_t mb,
                  int64_t kb, int64_t kn) {
    Tile<A, decltype(rows)::value, NV> t;
    const float* x = g.X + m * g.ldx + kb;
    const float* w = panel + kb * kPanel + c0;
    float* a = acc + (m - mb) * cols;
    if (kb == 0) {
      t.mul(kn, x, g.ldx, w, kPanel);
    } else {
      t.load(a, cols);
      t.fma(kn, x, g.ldx, w, kPanel);
    }
    if (kb + kn == g.K)
      t.store(g.Y + m * g.ldy + n0, g.ldy, ncols, g.bias + n0, g.act,
              g.R ? g.R + m * g.ldr + n0 : nullptr, g.ldr);
    else
      t.store_raw(a, cols);
  };
  for (int64_t c0 = 0; c0 < kPanel; c0 += cols) {
    const int64_t n0 = p * kPanel + c0;
    if (n0 >= g.N) break;
    const int64_t ncols = g.N - n0 < cols ? g.N - n0 : cols;
    for (int64_t mb = m0; mb < m1; mb += kMb) {
      const int64_t me = m1 - mb < kMb ? m1 : mb + kMb;
      for (int64_t kb = 0; kb < g.K; kb += KC) {
        const int64_t kn = g.K - kb < KC ? g.K - kb : KC;
        int64_t m = mb;
        for (; m + MR <= me; m += MR)
          tile(std::integral_constant<int, MR>(), m, c0, n0, ncols, mb, kb, kn);
        for (; m < me; ++m)  // leftover rows, one at a time
          tile(std::integral_constant<int, 1>(), m, c0, n0, ncols, mb, kb, kn);
      }
    }
  }
}

}  // namespace tmo::k::detail
