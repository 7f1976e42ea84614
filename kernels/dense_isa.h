// Internal: the per-ISA entry points of the dense kernels (defined in *.avx512.cpp /
// *.avx2.cpp from the templates in *_impl.h, the scalar ones beside their public function);
// the public functions reach them through the kernel table (dispatch.h).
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
  // bf16 output instead of Y (kernels that support it, Matmul::bf16_output): Y rounded to
  // bf16 as f32_to_bf16_rows rounds it, rows ldyb apart
  uint16_t* Yb = nullptr;
  int64_t ldyb = 0;
};
constexpr int64_t kPanel = 64;  // columns per packed weight panel

// Microkernels are named as XNNPACK names them, type_op_tile_isa: f32_gemm_6x4v_avx512 is
// the f32 product on tiles of 6 rows x 4 vectors (of 16 lanes) with AVX-512. Kernels without
// a register tile are type_op_isa (f32_layernorm_avx512; the sequence kernels' baseline path is
// sse2, f32_scan_sse2).
using GemmFn = void (*)(const GemmArgs& g, int64_t m0, int64_t m1, int64_t p0, int64_t p1);
using AttnFn = void (*)(const AttnDesc& d, const float* q, const float* k, const float* v, float* o,
                        const int32_t* kv_valid);
// Rows [m0, m1) x panels [p0, p1) of Y = act(X W^T + bias) + R.
void f32_gemm_1x1_scalar(const GemmArgs& g, int64_t m0, int64_t m1, int64_t p0, int64_t p1);
void f32_gemm_6x2v_avx2(const GemmArgs& g, int64_t m0, int64_t m1, int64_t p0, int64_t p1);
void f32_gemm_6x4v_avx512(const GemmArgs& g, int64_t m0, int64_t m1, int64_t p0, int64_t p1);
// The same with K in chunks of 128 panel rows (gemm_impl.h): the same bits.
void f32_gemm_6x2v_kc128_avx2(const GemmArgs& g, int64_t m0, int64_t m1, int64_t p0, int64_t p1);
void f32_gemm_6x4v_kc128_avx512(const GemmArgs& g, int64_t m0, int64_t m1, int64_t p0, int64_t p1);
// AVX512-BF16 dot products (vdpbf16ps) on the bf16 panels.
void bf16_gemm_6x4v_avx512bf16(const GemmArgs& g, int64_t m0, int64_t m1, int64_t p0, int64_t p1);
// AMX tiles (gemm_bf16.amx.cpp): Kp a multiple of 32, m0 a multiple of 16, Xb readable for
// rows up to m1 rounded up to 32.
void bf16_gemm_32x32_amx(const GemmArgs& g, int64_t m0, int64_t m1, int64_t p0, int64_t p1);
// X rows -> bf16 (round to nearest even), columns K..ldb zero.
void f32_to_bf16_rows_avx512bf16(const float* X, int64_t ldx, uint16_t* Xb, int64_t ldb, int64_t r0,
                                 int64_t r1, int64_t K);
// Attention (d has its defaults filled in): the blocked online-softmax kernel on tiles of 6
// query rows x up to NV vectors, the scalar loops, and bf16 on AVX512-BF16 dot products
// (attention_bf16.avx512.cpp) and on AMX tiles (attention.amx.cpp).
void f32_attention_scalar(const AttnDesc& d, const float* q, const float* k, const float* v,
                          float* o, const int32_t* kv_valid);
void f32_attention_6x2v_avx2(const AttnDesc& d, const float* q, const float* k, const float* v,
                             float* o, const int32_t* kv_valid);
void f32_attention_6x4v_avx512(const AttnDesc& d, const float* q, const float* k, const float* v,
                               float* o, const int32_t* kv_valid);
void bf16_attention_6x4v_avx512bf16(const AttnDesc& d, const float* q, const float* k,
                                    const float* v, float* o, const int32_t* kv_valid);
void bf16_attention_amx(const AttnDesc& d, const float* q, const float* k, const float* v, float* o,
                        const int32_t* kv_valid);

#define TMO_DENSE_DECL(S)                                                                          \
  void f32_layernorm_##S(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t r0,           \
                         int64_t r1, int64_t C, const float* gamma, const float* beta, float eps); \
  void f32_adaln_##S(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t r0, int64_t r1,   \
                     int64_t C, int64_t rows_per_item, const float* ss, int64_t ld_ss, float eps,  \
                     bool act_silu);                                                               \
  void f32_groupnorm_##S(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t r0,           \
                         int64_t r1, int64_t C, int64_t groups, const float* gamma,                \
                         const float* beta, float eps);                                            \
  void f32_act_row_##S(float* x, int64_t n, Act act);                                              \
  void f32_mul_act_row_##S(const float* x, const float* g, float* y, int64_t n, Act act);          \
  void f32_axpby_row_##S(float alpha, const float* a, float beta, const float* b, float* y,        \
                         int64_t n);                                                               \
  void f32_add_row_row_##S(const float* x, const float* v, float* y, int64_t n);                   \
  void f32_softmax_row_##S(float* x, int64_t n);
TMO_DENSE_DECL(scalar)
TMO_DENSE_DECL(avx512)
TMO_DENSE_DECL(avx2)
#undef TMO_DENSE_DECL

// Worth an OpenMP region: enough elements to amortise the fork/join (~ a few microseconds).
inline bool worth_threads(int64_t elems) { return elems >= (int64_t(1) << 15); }

}  // namespace tmo::k::detail
