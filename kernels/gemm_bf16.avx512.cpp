// bf16 matrix product with AVX512-BF16 dot products. Packed weights: panels of 64 columns,
// Wp[p][k/2][64][2] (the two k of a pair adjacent, as vdpbf16ps reads them); X is bf16
// (M, Kp) with Kp = K rounded up to even (pad column zero).
//   acc[r][c] += X[r][2i] W[c][2i] + X[r][2i+1] W[c][2i+1]   (products exact, f32 sums)
#include "kernels/gemm_impl.h"

namespace tmo::k::detail {

namespace {
using A = xsimd::avx512f;

// The epilogue of rows m .. m + MR - 1 into bf16 (g.Yb): the f32 epilogue's values, rounded as
// f32_to_bf16_rows rounds them (whole groups of 16 columns in vectors, the rest one by one).
template <int MR>
void store_bf16(const GemmArgs& g, const Tile<A, MR, 4>& t, int64_t m, int64_t n0, int64_t ncols,
                const float* R) {
  uint16_t* yb = g.Yb + m * g.ldyb + n0;
  if (ncols == kPanel && (g.act == Act::none || g.act == Act::gelu)) {
    __m512 bias[4];
    for (int j = 0; j < 4; ++j) bias[j] = _mm512_loadu_ps(g.bias + n0 + j * 16);
    for (int r = 0; r < MR; ++r)
      for (int j = 0; j < 4; ++j) {
        __m512 v = _mm512_add_ps(t.acc[r][j], bias[j]);
        if (g.act == Act::gelu) v = act_vec<A>(xsimd::batch<float, A>(v), Act::gelu);
        if (R) v = _mm512_add_ps(v, _mm512_loadu_ps(R + r * g.ldr + j * 16));
        _mm256_storeu_si256(reinterpret_cast<__m256i*>(yb + r * g.ldyb + j * 16),
                            (__m256i)_mm512_cvtneps_pbh(v));
      }
    return;
  }
  alignas(64) float buf[MR * kPanel];
  t.store(buf, kPanel, ncols, g.bias + n0, g.act, R, g.ldr);
  for (int r = 0; r < MR; ++r)  // row r alone: its padding (ldb = ncols) is nothing
    f32_to_bf16_rows_avx512bf16(buf + r * kPanel, kPanel, yb + r * g.ldyb, ncols, 0, 1, ncols);
}

// acc (zero) += rows m .. m + MR - 1 of Xb times the panel, in t's own registers
template <int MR>
void rows_bf16(const GemmArgs& g, int64_t m, const uint16_t* panel, int64_t n0, int64_t ncols) {
  Tile<A, MR, 4> t;
  t.zero();
  const int64_t K2 = g.Kp / 2;
  if (K2 < 1) __builtin_unreachable();  // K >= 1: the accumulators need no zeroed copy in memory
  const uint16_t* x = g.Xb + m * g.Kp;
  for (int64_t k2 = 0; k2 < K2; ++k2) {
    __m512bh b[4];
    for (int j = 0; j < 4; ++j)
      b[j] = (__m512bh)_mm512_loadu_si512(panel + (k2 * kPanel + j * 16) * 2);
    for (int r = 0; r < MR; ++r) {
      int32_t pair;
      __builtin_memcpy(&pair, x + r * g.Kp + 2 * k2, 4);
      const __m512bh a = (__m512bh)_mm512_set1_epi32(pair);
      for (int j = 0; j < 4; ++j) t.acc[r][j] = _mm512_dpbf16_ps(t.acc[r][j], a, b[j]);
    }
  }
  const float* R = g.R ? g.R + m * g.ldr + n0 : nullptr;
  if (g.Yb) return store_bf16(g, t, m, n0, ncols, R);
  float* y = g.Y + m * g.ldy + n0;
  // the models' epilogues (none, gelu) on a whole panel, straight from the registers: Tile::store's
  // sums in its order (the same bits), without its switch over the activation per vector
  auto whole_panel = [&](auto act) {
    __m512 bias[4];
    for (int j = 0; j < 4; ++j) bias[j] = _mm512_loadu_ps(g.bias + n0 + j * 16);
    for (int r = 0; r < MR; ++r)
      for (int j = 0; j < 4; ++j) {
        __m512 v = _mm512_add_ps(t.acc[r][j], bias[j]);
        if constexpr (decltype(act)::value != Act::none)
          v = act_vec<A>(xsimd::batch<float, A>(v), decltype(act)::value);
        if (R) v = _mm512_add_ps(v, _mm512_loadu_ps(R + r * g.ldr + j * 16));
        _mm512_storeu_ps(y + r * g.ldy + j * 16, v);
      }
  };
  if (ncols == kPanel && g.act == Act::none)
    return whole_panel(std::integral_constant<Act, Act::none>());
  if (ncols == kPanel && g.act == Act::gelu)
    return whole_panel(std::integral_constant<Act, Act::gelu>());
  t.store(y, g.ldy, ncols, g.bias + n0, g.act, R, g.ldr);
}
}  // namespace

void bf16_gemm_6x4v_avx512bf16(const GemmArgs& g, int64_t m0, int64_t m1, int64_t p0, int64_t p1) {
  const auto* W = static_cast<const uint16_t*>(g.Wp);
  for (int64_t p = p0; p < p1; ++p) {
    const uint16_t* panel = W + p * g.Kp * kPanel;
    const int64_t n0 = p * kPanel;
    const int64_t ncols = g.N - n0 < kPanel ? g.N - n0 : kPanel;
    int64_t m = m0;
    for (; m + 6 <= m1; m += 6) rows_bf16<6>(g, m, panel, n0, ncols);
    for (; m < m1; ++m) rows_bf16<1>(g, m, panel, n0, ncols);
  }
}

// Xb[r][k] = bf16(X[r][k]) (round to nearest even), Xb[r][K .. ldb) = 0 (K's padding).
void f32_to_bf16_rows_avx512bf16(const float* X, int64_t ldx, uint16_t* Xb, int64_t ldb, int64_t r0,
                                 int64_t r1, int64_t K) {
  for (int64_t r = r0; r < r1; ++r) {
    const float* x = X + r * ldx;
    uint16_t* y = Xb + r * ldb;
    int64_t k = 0;
    for (; k + 16 <= K; k += 16)
      _mm256_storeu_si256(reinterpret_cast<__m256i*>(y + k),
                          (__m256i)_mm512_cvtneps_pbh(_mm512_loadu_ps(x + k)));
    for (; k < K; ++k) y[k] = f32_to_bf16(x[k]);
    for (k = K; k < ldb; ++k) y[k] = 0;
  }
}

}  // namespace tmo::k::detail
