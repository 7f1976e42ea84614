// LayerNorm, AdaLN, GroupNorm: rows split over OpenMP threads, each chunk done by the ISA's
// routine (norm_impl.h) or the scalar loops below (the same two-pass statistics).
#include <cmath>
#include <string>

#include "kernels/act.h"
#include "kernels/dispatch.h"
#include "kernels/error.h"
#include "kernels/parallel.h"

namespace tmo::k {
using namespace detail;

namespace {
void stats_scalar(const float* x, int64_t n, float eps, float& mean, float& rstd) {
  float s = 0.f, q = 0.f;
  for (int64_t i = 0; i < n; ++i) s += x[i];
  mean = s / float(n);
  for (int64_t i = 0; i < n; ++i) q += (x[i] - mean) * (x[i] - mean);
  rstd = 1.f / std::sqrt(q / float(n) + eps);
}
}  // namespace

namespace detail {
void f32_layernorm_scalar(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t r0,
                          int64_t r1, int64_t C, const float* gamma, const float* beta, float eps) {
  for (int64_t r = r0; r < r1; ++r) {
    float mean, rstd;
    stats_scalar(x + r * ldx, C, eps, mean, rstd);
    for (int64_t i = 0; i < C; ++i) {
      float v = (x[r * ldx + i] - mean) * rstd;
      if (gamma) v *= gamma[i];
      if (beta) v += beta[i];
      y[r * ldy + i] = v;
    }
  }
}
void f32_adaln_scalar(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t r0, int64_t r1,
                      int64_t C, int64_t rows_per_item, const float* ss, int64_t ld_ss, float eps,
                      bool act_silu) {
  for (int64_t r = r0; r < r1; ++r) {
    const float* scale = ss + (r / rows_per_item) * ld_ss;
    float mean, rstd;
    stats_scalar(x + r * ldx, C, eps, mean, rstd);
    for (int64_t i = 0; i < C; ++i) {
      float v = (x[r * ldx + i] - mean) * rstd * (1.f + scale[i]) + scale[C + i];
      y[r * ldy + i] = act_silu ? act_scalar(v, Act::silu) : v;
    }
  }
}
void f32_groupnorm_scalar(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t r0,
                          int64_t r1, int64_t C, int64_t groups, const float* gamma,
                          const float* beta, float eps) {
  const int64_t gs = C / groups;
  for (int64_t r = r0; r < r1; ++r)
    for (int64_t g = 0; g < groups; ++g) {
      float mean, rstd;
      stats_scalar(x + r * ldx + g * gs, gs, eps, mean, rstd);
      for (int64_t i = g * gs; i < (g + 1) * gs; ++i) {
        float v = (x[r * ldx + i] - mean) * rstd;
        if (gamma) v *= gamma[i];
        if (beta) v += beta[i];
        y[r * ldy + i] = v;
      }
    }
}
}  // namespace detail

namespace {
// Runs f(r0, r1) over rows split in equal contiguous chunks, one per thread.
template <class F>
void over_rows(int64_t rows, int64_t C, F f) {
  parallel_ranges(rows, worth_threads(rows * C), f);
}
}  // namespace

void layernorm(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t rows, int64_t C,
               const float* gamma, const float* beta, float eps) {
  auto f = kernels().layernorm;
  over_rows(rows, C,
            [&](int64_t r0, int64_t r1) { f(x, ldx, y, ldy, r0, r1, C, gamma, beta, eps); });
}

void adaln(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t rows, int64_t C,
           int64_t rows_per_item, const float* ss, int64_t ld_ss, float eps, bool act_silu) {
  if (rows_per_item <= 0) throw Error("adaln: rows_per_item must be positive");
  auto f = kernels().adaln;
  over_rows(rows, C, [&](int64_t r0, int64_t r1) {
    f(x, ldx, y, ldy, r0, r1, C, rows_per_item, ss, ld_ss, eps, act_silu);
  });
}

bool adaln_bf16_supported(int64_t C) {
  return C > 0 && C <= kAdaLnBf16MaxC && kernels().f32_to_bf16_rows;
}

void adaln_bf16(const float* x, int64_t ldx, uint16_t* yb, int64_t ldyb, int64_t rows, int64_t C,
                int64_t rows_per_item, const float* ss, int64_t ld_ss, float eps, bool act_silu) {
  if (rows_per_item <= 0) throw Error("adaln: rows_per_item must be positive");
  if (!adaln_bf16_supported(C) || ldyb < C)
    throw Error("adaln: no bf16 output for C=" + std::to_string(C) + " on this CPU");
  auto f = kernels().adaln;
  auto to_bf16 = kernels().f32_to_bf16_rows;
  over_rows(rows, C, [&](int64_t r0, int64_t r1) {
    alignas(64) float row[kAdaLnBf16MaxC];
    for (int64_t r = r0; r < r1; ++r) {  // row r as row 0 of its own item's scale/shift
      f(x + r * ldx, ldx, row, C, 0, 1, C, 1, ss + (r / rows_per_item) * ld_ss, ld_ss, eps,
        act_silu);
      to_bf16(row, C, yb + r * ldyb, ldyb, 0, 1, C);
    }
  });
}

void groupnorm(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t rows, int64_t C,
               int64_t groups, const float* gamma, const float* beta, float eps) {
  if (groups <= 0 || C % groups != 0)
    throw Error("groupnorm: " + std::to_string(C) + " channels do not split into " +
                std::to_string(groups) + " groups");
  auto f = kernels().groupnorm;
  over_rows(rows, C, [&](int64_t r0, int64_t r1) {
    f(x, ldx, y, ldy, r0, r1, C, groups, gamma, beta, eps);
  });
}

}  // namespace tmo::k
