// Private: the per-ISA entry points of the sequence kernels. kernels/<op>.cpp holds the public
// function (argument checks, then the kernel table's entry, dispatch.h) and the baseline
// instantiation (xsimd::sse2, which every x86-64 has); kernels/<op>.avx2.cpp / .avx512.cpp
// instantiate kernels/<op>_impl.h for their arch.
#pragma once
#include <cstdint>

#include "kernels/kernels.h"

namespace tmo::k::seq {

struct SplitSumArgs {
  const float* X;
  float *a, *b;
  int64_t lda, ldb, B, T, C;
  float* Y = nullptr;  // set: write interleave(a', b') to Y instead of a', b'
};
struct DwconvArgs {
  const float* x;
  int64_t ldx;
  float* y;
  int64_t ldy, B, N, C;
  const float* W;
  int64_t Kw;
  const float* bias;
  bool silu, reverse;
};
struct Wkv6Args {
  const float *r, *k, *v, *w, *u;
  int64_t ldr, ldk, ldv, ldw;
  float* y;
  int64_t ldy, B, N, D, hs;
  bool bidirectional;
};
struct ScanArgs {
  ScanDesc d;  // lds resolved (no zeros)
  const float *u, *delta, *dt_bias, *A, *Bm, *Cm, *Dskip, *z;
  float* y;
};

#define TMO_SEQ_DECLARE(isa)                       \
  void f32_split_sum_##isa(const SplitSumArgs& a); \
  void f32_dwconv_##isa(const DwconvArgs& a);      \
  void f32_wkv6_##isa(const Wkv6Args& a);          \
  void f32_scan_##isa(const ScanArgs& a);
TMO_SEQ_DECLARE(sse2)
TMO_SEQ_DECLARE(avx2)
TMO_SEQ_DECLARE(avx512)
#undef TMO_SEQ_DECLARE

}  // namespace tmo::k::seq
