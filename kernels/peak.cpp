// The machine's float32 FMA peak and (on AVX512-BF16) its bf16 dot-product peak, measured: a
// register-resident loop of independent FMAs (or VDPBF16PS) on `threads` OpenMP threads. Read
// every other rate (timotion bench, the microbenchmarks) as a fraction of one of them, measured
// in the same run: f32 work against the FMA peak, bf16 products against the dot-product peak.
#include <omp.h>

#include <algorithm>
#include <chrono>

#include "kernels/kernels.h"

namespace tmo::k {

namespace {
// The probes' loop, in assembly (the compiler would spill an array of 16 accumulators): zmm16
// and zmm17 = `bcast` of x and of y; zmm0..15 = 0; then `iters` times zmm0..15 += insn(zmm16,
// zmm17), 16 independent chains (they cover a latency of 4 x 2 pipes with room to spare);
// out = zmm0 + zmm1 (keeps the result alive).
// clang-format off
#define TMO_PEAK_STEP(insn, i) insn " %%zmm16, %%zmm17, %%zmm" #i "\n\t"
#define TMO_PEAK_LOOP(bcast, insn, iters, x, y, out)                                          \
  __asm__ volatile(                                                                          \
      bcast " %[x], %%zmm16\n\t"                                                             \
      bcast " %[y], %%zmm17\n\t"                                                             \
      "vxorps %%xmm0, %%xmm0, %%xmm0\n\t"                                                     \
      "vmovaps %%zmm0, %%zmm1\n\tvmovaps %%zmm0, %%zmm2\n\tvmovaps %%zmm0, %%zmm3\n\t"       \
      "vmovaps %%zmm0, %%zmm4\n\tvmovaps %%zmm0, %%zmm5\n\tvmovaps %%zmm0, %%zmm6\n\t"       \
      "vmovaps %%zmm0, %%zmm7\n\tvmovaps %%zmm0, %%zmm8\n\tvmovaps %%zmm0, %%zmm9\n\t"       \
      "vmovaps %%zmm0, %%zmm10\n\tvmovaps %%zmm0, %%zmm11\n\tvmovaps %%zmm0, %%zmm12\n\t"    \
      "vmovaps %%zmm0, %%zmm13\n\tvmovaps %%zmm0, %%zmm14\n\tvmovaps %%zmm0, %%zmm15\n\t"    \
      "1:\n\t"                                                                               \
      TMO_PEAK_STEP(insn, 0) TMO_PEAK_STEP(insn, 1) TMO_PEAK_STEP(insn, 2)                   \
      TMO_PEAK_STEP(insn, 3) TMO_PEAK_STEP(insn, 4) TMO_PEAK_STEP(insn, 5)                   \
      TMO_PEAK_STEP(insn, 6) TMO_PEAK_STEP(insn, 7) TMO_PEAK_STEP(insn, 8)                   \
      TMO_PEAK_STEP(insn, 9) TMO_PEAK_STEP(insn, 10) TMO_PEAK_STEP(insn, 11)                 \
      TMO_PEAK_STEP(insn, 12) TMO_PEAK_STEP(insn, 13) TMO_PEAK_STEP(insn, 14)                \
      TMO_PEAK_STEP(insn, 15)                                                                \
      "dec %[n]\n\t"                                                                         \
      "jnz 1b\n\t"                                                                           \
      "vaddps %%zmm1, %%zmm0, %%zmm0\n\t"                                                     \
      "vmovups %%zmm0, %[out]\n\t"                                                           \
      "vzeroupper\n\t"                                                                       \
      : [n] "+r"(iters), [out] "=m"(out)                                                     \
      : [x] "m"(x), [y] "m"(y)                                                               \
      : "xmm0", "xmm1", "xmm2", "xmm3", "xmm4", "xmm5", "xmm6", "xmm7", "xmm8", "xmm9",      \
        "xmm10", "xmm11", "xmm12", "xmm13", "xmm14", "xmm15", "xmm16", "xmm17", "cc")
// clang-format on

// FMA: 16 lanes x 2 FLOP per instruction.
__attribute__((target("avx512f"))) float fma_loop_avx512(int64_t iters) {
  float out[16];
  const float x = 0.999999f, y = 1e-7f;
  TMO_PEAK_LOOP("vbroadcastss", "vfmadd231ps", iters, x, y, out);
  return out[0];
}

// VDPBF16PS: 16 lanes x 2 products x 2 FLOP. x and y are bf16 pairs (1.0, 1.0) and (2^-24,
// 2^-24): the sums stay far from overflow over any run this is given.
__attribute__((target("avx512f,avx512bf16"))) float bf16_dot_loop_avx512bf16(int64_t iters) {
  float out[16];
  const uint32_t x = 0x3f803f80u, y = 0x33803380u;
  TMO_PEAK_LOOP("vpbroadcastd", "vdpbf16ps", iters, x, y, out);
  return out[0];
}
#undef TMO_PEAK_LOOP
#undef TMO_PEAK_STEP

// The best of 5 runs of `loop` (iters per thread, flops_per_iter each) on `threads` threads.
template <class Loop>
double best_rate(int threads, int64_t iters, double flops_per_iter, Loop loop) {
  double best = 0;
  for (int rep = 0; rep < 5; ++rep) {
    float sink = 0;
    const auto t0 = std::chrono::steady_clock::now();
#pragma omp parallel num_threads(threads) reduction(+ : sink)
    sink += loop(iters);
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (sink == 12345.f) best += 0;  // keep the result alive
    best = std::max(best, double(threads) * double(iters) * flops_per_iter / s);
  }
  return best;
}

}  // namespace

float fma_loop(int64_t iters) { return fma_loop_avx512(iters); }
float bf16_dot_loop(int64_t iters) { return bf16_dot_loop_avx512bf16(iters); }

double peak_fma_flops(int threads) {
  if (best_isa() != Isa::avx512 || threads < 1) return 0;
  // 2^22 x 16 x 16 x 2 FLOP: ~10 ms per thread
  return best_rate(threads, int64_t(1) << 22, 16 * 16 * 2, fma_loop_avx512);
}

double peak_bf16_dot_flops(int threads) {
  if (!cpu_has_bf16() || threads < 1) return 0;
  // 2^22 x 16 x 16 x 4 FLOP: ~10 ms per thread where VDPBF16PS issues as often as an FMA
  return best_rate(threads, int64_t(1) << 22, 16 * 16 * 4, bf16_dot_loop_avx512bf16);
}

}  // namespace tmo::k
