// Internal: the per-ISA entry points of the dense kernels (defined in *.avx512.cpp /
// *.avx2.cpp from the templates in *_impl.h; the public functions dispatch on isa()).
#pragma once
#include <cstdint>

#include "kernels/kernels.h"

namespace tmo::k::detail {

// Arguments of one matrix-product call on packed weights (see matmul.cpp for the layout).
struct GemmArgs {
  const float* X = nullptr;      // (M, K), ld ldx  (f32 path)
  const uint16_t* Xb = nullptr;  // (M, Kp) bf16, ld Kp (bf16 path)
  int64_t ldx = 0, M = 0, K = 0, Kp = 0, N = 0;
  const void* Wp = nullptr;     // packed panels of 64 columns
  const float* bias = nullptr;  // Np floats (zeros when the layer has none)
  Act act = Act::none;
  const float* R = nullptr;  // residual or null
  int64_t ldr = 0;
  float* Y = nullptr;
  int64_t ldy = 0;
};
constexpr int64_t kPanel = 64;  // columns per packed weight panel

#define TMO_DENSE_DECL(S)                                                                          \
  void gemm_f32_##S(const GemmArgs& g, int64_t m0, int64_t m1, int64_t p0, int64_t p1);            \
  void layernorm_##S(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t r0, int64_t r1,   \
                     int64_t C, const float* gamma, const float* beta, float eps);                 \
  void adaln_##S(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t r0, int64_t r1,       \
                 int64_t C, int64_t rows_per_item, const float* ss, int64_t ld_ss, float eps,      \
                 bool act_silu);                                                                   \
  void groupnorm_##S(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t r0, int64_t r1,   \
                     int64_t C, int64_t groups, const float* gamma, const float* beta, float eps); \
  void act_row_##S(float* x, int64_t n, Act act);                                                  \
  void mul_act_row_##S(const float* x, const float* g, float* y, int64_t n, Act act);              \
  void axpby_row_##S(float alpha, const float* a, float beta, const float* b, float* y,            \
                     int64_t n);                                                                   \
  void add_row_row_##S(const float* x, const float* v, float* y, int64_t n);                       \
  void softmax_row_##S(float* x, int64_t n);                                                       \
  void attention_##S(const AttnDesc& d, const float* q, const float* k, const float* v, float* o,  \
                     const int32_t* kv_valid);
TMO_DENSE_DECL(avx512)
TMO_DENSE_DECL(avx2)
#undef TMO_DENSE_DECL

// bf16 path (AVX512-BF16): X rows -> bf16 (round to nearest even), and the product.
void to_bf16_rows_avx512(const float* X, int64_t ldx, uint16_t* Xb, int64_t ldb, int64_t r0,
                         int64_t r1, int64_t K);
void gemm_bf16_avx512(const GemmArgs& g, int64_t m0, int64_t m1, int64_t p0, int64_t p1);
// bf16 path on AMX tiles (gemm_bf16.amx.cpp): Kp a multiple of 32, m0 a multiple of 16, Xb
// readable for rows up to m1 rounded up to 32.
void gemm_bf16_amx(const GemmArgs& g, int64_t m0, int64_t m1, int64_t p0, int64_t p1);
// bf16 attention on AMX tiles (attention.amx.cpp); d has its defaults filled in.
void attention_bf16_amx(const AttnDesc& d, const float* q, const float* k, const float* v, float* o,
                        const int32_t* kv_valid);

// Worth an OpenMP region: enough elements to amortise the fork/join (~ a few microseconds).
inline bool worth_threads(int64_t elems) { return elems >= (int64_t(1) << 15); }

}  // namespace tmo::k::detail
