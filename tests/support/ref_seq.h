// Scalar double-precision references of the sequence kernels (kernels.h, "two-person
// sequence", "1-D convolutions" dwconv, RWKV-6, Mamba-1), written as plain loops from the math.
// Inputs and outputs are float, in the kernels' layouts; all accumulation is in double.
#pragma once
#include <cstdint>
#include <vector>

#include "kernels/kernels.h"

namespace tmo::test {

void ref_interleave(const float* a, int64_t lda, const float* b, int64_t ldb, float* X, int64_t B,
                    int64_t T, int64_t C);
void ref_split_sum(const float* X, float* a, int64_t lda, float* b, int64_t ldb, int64_t B,
                   int64_t T, int64_t C);
void ref_dwconv_causal(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t B, int64_t N,
                       int64_t C, const float* W, int64_t Kw, const float* bias, bool silu,
                       bool reverse);
void ref_token_shift(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t B, int64_t N,
                     int64_t D, int64_t hs, int64_t d);
// WKV-6 as the two linear scans of kernels.h (state in double).
void ref_wkv6_scan(const float* r, int64_t ldr, const float* k, int64_t ldk, const float* v,
                   int64_t ldv, const float* w, int64_t ldw, const float* u, float* y, int64_t ldy,
                   int64_t B, int64_t N, int64_t D, int64_t hs, bool bidirectional);
// WKV-6 as mixers.md's closed form, O(N^2) per head:
//   y_n[i] = sum_j r_n[j] ( u[j] k_n[j] v_n[i] + sum_{m<n} k_m[j] v_m[i] prod_{m<p<n} e_p[j]
//                                              + sum_{m>n} k_m[j] v_m[i] prod_{n<p<m} e_p[j] )
// (the m > n sum only when bidirectional).
void ref_wkv6_brute(const float* r, int64_t ldr, const float* k, int64_t ldk, const float* v,
                    int64_t ldv, const float* w, int64_t ldw, const float* u, float* y, int64_t ldy,
                    int64_t B, int64_t N, int64_t D, int64_t hs, bool bidirectional);
void ref_selective_scan(const k::ScanDesc& d, const float* u, const float* delta,
                        const float* dt_bias, const float* A, const float* Bm, const float* Cm,
                        const float* Dskip, const float* z, float* y);

}  // namespace tmo::test
