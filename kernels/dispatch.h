// Internal: the kernel table. One table per ISA path (scalar, AVX2, AVX-512), a struct of
// function pointers per op and type, filled once on first use (thread-safe: a function-local
// static) from what the CPU can run. Every public kernel calls through kernels(), the table
// of the path isa() selects, so set_isa() (the tests' "every ISA" runs) switches all of them.
#pragma once
#include "kernels/dense_isa.h"
#include "kernels/seq_impl.h"

namespace tmo::k::detail {

// A matrix-product microkernel and its name (what Matmul::impl_name() reports).
struct GemmKernel {
  GemmFn run = nullptr;
  const char* name = "";
};
struct AttnKernel {
  AttnFn run = nullptr;
  const char* name = "";
};

struct KernelTable {
  Isa isa = Isa::scalar;
  // Matrix product on packed panels (dense_isa.h).
  GemmKernel f32_gemm;       // whole K per tile
  GemmKernel f32_gemm_kc;    // K in chunks; null where there is none (scalar)
  GemmKernel bf16_gemm;      // AVX512-BF16; null where the CPU lacks it (bf16 then emulated)
  GemmKernel bf16_gemm_amx;  // AMX tiles; null off AVX512-BF16; used only when amx_enabled()
  decltype(&f32_to_bf16_rows_avx512bf16) f32_to_bf16_rows = nullptr;  // set with bf16_gemm
  // Attention; bf16_attention is set like bf16_gemm, bf16_attention_amx like bf16_gemm_amx.
  AttnKernel f32_attention, bf16_attention, bf16_attention_amx;
  // Norms over rows [r0, r1).
  decltype(&f32_layernorm_scalar) layernorm = nullptr;
  decltype(&f32_adaln_scalar) adaln = nullptr;
  decltype(&f32_groupnorm_scalar) groupnorm = nullptr;
  // Element-wise, one row.
  decltype(&f32_act_row_scalar) act_row = nullptr;
  decltype(&f32_mul_act_row_scalar) mul_act_row = nullptr;
  decltype(&f32_axpby_row_scalar) axpby_row = nullptr;
  decltype(&f32_add_row_row_scalar) add_row_row = nullptr;
  decltype(&f32_softmax_row_scalar) softmax_row = nullptr;
  // Sequence kernels (seq_impl.h); the scalar path's are the SSE2 baseline's.
  decltype(&seq::f32_split_sum_sse2) split_sum = nullptr;
  decltype(&seq::f32_dwconv_sse2) dwconv = nullptr;
  decltype(&seq::f32_wkv6_sse2) wkv6 = nullptr;
  decltype(&seq::f32_scan_sse2) scan = nullptr;
};

// The table of one path (only paths up to best_isa() may be run), and that of isa().
const KernelTable& kernels(Isa isa);
inline const KernelTable& kernels() { return kernels(isa()); }

}  // namespace tmo::k::detail
