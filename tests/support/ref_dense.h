// Plain double-precision references for the dense kernels, written from the math in
// kernels/kernels.h (no blocking, no SIMD). Outputs are dense (ld = number of columns).
#pragma once
#include <cstdint>
#include <vector>

#include "kernels/kernels.h"

namespace tmo::test {

double ref_act(double x, k::Act a);
// Y = act(X W^T + bias) (+ R); X (M, K) with ldx, W (N, K), R (M, N) with ldr.
std::vector<float> ref_matmul(const float* X, int64_t ldx, const float* W, const float* bias,
                              int64_t M, int64_t K, int64_t N, k::Act act, const float* R,
                              int64_t ldr);
std::vector<float> ref_layernorm(const float* x, int64_t ldx, int64_t rows, int64_t C,
                                 const float* gamma, const float* beta, double eps);
std::vector<float> ref_adaln(const float* x, int64_t ldx, int64_t rows, int64_t C,
                             int64_t rows_per_item, const float* ss, int64_t ld_ss, double eps,
                             bool silu);
std::vector<float> ref_groupnorm(const float* x, int64_t ldx, int64_t rows, int64_t C,
                                 int64_t groups, const float* gamma, const float* beta, double eps);
std::vector<float> ref_softmax(const float* x, int64_t ld, int64_t rows, int64_t cols);
// o (B, Nq, H*dh) dense.
std::vector<float> ref_attention(const k::AttnDesc& d, const float* q, const float* k,
                                 const float* v, const int32_t* kv_valid);
// y (B, T, Cout) dense; W (Cout, Cin, Kw).
std::vector<float> ref_conv1d(const k::Conv1dDesc& d, int64_t T, const float* x, const float* W,
                              const float* bias, const float* R);

// Uniform random floats in [lo, hi), deterministic per seed.
std::vector<float> random_floats(size_t n, uint32_t seed, float lo = -1.f, float hi = 1.f);

}  // namespace tmo::test
