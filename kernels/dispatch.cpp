// The kernel tables (dispatch.h): filled once, on first use.
#include "kernels/dispatch.h"

namespace tmo::k::detail {

namespace {
#define TMO_FILL_COMMON(t, S, SEQ)        \
  t.layernorm = f32_layernorm_##S;        \
  t.adaln = f32_adaln_##S;                \
  t.groupnorm = f32_groupnorm_##S;        \
  t.act_row = f32_act_row_##S;            \
  t.mul_act_row = f32_mul_act_row_##S;    \
  t.axpby_row = f32_axpby_row_##S;        \
  t.add_row_row = f32_add_row_row_##S;    \
  t.softmax_row = f32_softmax_row_##S;    \
  t.split_sum = seq::f32_split_sum_##SEQ; \
  t.dwconv = seq::f32_dwconv_##SEQ;       \
  t.wkv6 = seq::f32_wkv6_##SEQ;           \
  t.scan = seq::f32_scan_##SEQ;

#define TMO_KERNEL(f) \
  { f, #f }
// The SIMD paths: the f32 product (whole K and K in chunks) and attention on TILE, and the rest.
#define TMO_FILL_SIMD(t, TILE, S)                           \
  t.f32_gemm = TMO_KERNEL(f32_gemm_##TILE##_##S);           \
  t.f32_gemm_kc = TMO_KERNEL(f32_gemm_##TILE##_kc128_##S);  \
  t.f32_attention = TMO_KERNEL(f32_attention_##TILE##_##S); \
  TMO_FILL_COMMON(t, S, S)

KernelTable make_table(Isa isa) {
  KernelTable t;
  t.isa = isa;
  switch (isa) {
    case Isa::scalar:
      t.f32_gemm = TMO_KERNEL(f32_gemm_1x1_scalar);
      t.f32_attention = TMO_KERNEL(f32_attention_scalar);
      TMO_FILL_COMMON(t, scalar, sse2)
      break;
    case Isa::avx2:
      TMO_FILL_SIMD(t, 6x2v, avx2)
      break;
    case Isa::avx512:
      TMO_FILL_SIMD(t, 6x4v, avx512)
      if (cpu_has_bf16()) {  // AMX-BF16 implies AVX512-BF16; amx_enabled() decides per use
        t.bf16_gemm = TMO_KERNEL(bf16_gemm_6x4v_avx512bf16);
        t.f32_to_bf16_rows = f32_to_bf16_rows_avx512bf16;
        t.bf16_attention = TMO_KERNEL(bf16_attention_6x4v_avx512bf16);
        t.bf16_gemm_amx = TMO_KERNEL(bf16_gemm_32x32_amx);
        t.bf16_attention_amx = TMO_KERNEL(bf16_attention_amx);
      }
      break;
  }
  return t;
}
#undef TMO_FILL_SIMD
#undef TMO_KERNEL
#undef TMO_FILL_COMMON
}  // namespace

const KernelTable& kernels(Isa isa) {
  static const KernelTable tables[3] = {make_table(Isa::scalar), make_table(Isa::avx2),
                                        make_table(Isa::avx512)};
  return tables[int(isa)];
}

}  // namespace tmo::k::detail
