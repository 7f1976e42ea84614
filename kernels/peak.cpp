// The machine's float32 FMA peak, measured: a register-resident loop of independent FMAs on
// `threads` OpenMP threads. Read every other rate (timotion bench, the microbenchmarks) as a
// fraction of it, measured in the same run.
#include <omp.h>

#include <algorithm>
#include <chrono>

#include "kernels/kernels.h"

namespace tmo::k {

namespace {
// zmm0..15 += zmm16 * zmm17, iters times, in assembly (the compiler would spill an array of
// 16 accumulators); 16 chains cover FMA latency (4) x 2 pipes with room to spare.
__attribute__((target("avx512f"))) float fma_loop_avx512(int64_t iters) {
  float out[16];
  const float x = 0.999999f, y = 1e-7f;
  __asm__ volatile(
      "vbroadcastss %[x], %%zmm16\n\t"
      "vbroadcastss %[y], %%zmm17\n\t"
      "vxorps %%xmm0, %%xmm0, %%xmm0\n\t"
      "vmovaps %%zmm0, %%zmm1\n\tvmovaps %%zmm0, %%zmm2\n\tvmovaps %%zmm0, %%zmm3\n\t"
      "vmovaps %%zmm0, %%zmm4\n\tvmovaps %%zmm0, %%zmm5\n\tvmovaps %%zmm0, %%zmm6\n\t"
      "vmovaps %%zmm0, %%zmm7\n\tvmovaps %%zmm0, %%zmm8\n\tvmovaps %%zmm0, %%zmm9\n\t"
      "vmovaps %%zmm0, %%zmm10\n\tvmovaps %%zmm0, %%zmm11\n\tvmovaps %%zmm0, %%zmm12\n\t"
      "vmovaps %%zmm0, %%zmm13\n\tvmovaps %%zmm0, %%zmm14\n\tvmovaps %%zmm0, %%zmm15\n\t"
      "1:\n\t"
      "vfmadd231ps %%zmm16, %%zmm17, %%zmm0\n\tvfmadd231ps %%zmm16, %%zmm17, %%zmm1\n\t"
      "vfmadd231ps %%zmm16, %%zmm17, %%zmm2\n\tvfmadd231ps %%zmm16, %%zmm17, %%zmm3\n\t"
      "vfmadd231ps %%zmm16, %%zmm17, %%zmm4\n\tvfmadd231ps %%zmm16, %%zmm17, %%zmm5\n\t"
      "vfmadd231ps %%zmm16, %%zmm17, %%zmm6\n\tvfmadd231ps %%zmm16, %%zmm17, %%zmm7\n\t"
      "vfmadd231ps %%zmm16, %%zmm17, %%zmm8\n\tvfmadd231ps %%zmm16, %%zmm17, %%zmm9\n\t"
      "vfmadd231ps %%zmm16, %%zmm17, %%zmm10\n\tvfmadd231ps %%zmm16, %%zmm17, %%zmm11\n\t"
      "vfmadd231ps %%zmm16, %%zmm17, %%zmm12\n\tvfmadd231ps %%zmm16, %%zmm17, %%zmm13\n\t"
      "vfmadd231ps %%zmm16, %%zmm17, %%zmm14\n\tvfmadd231ps %%zmm16, %%zmm17, %%zmm15\n\t"
      "dec %[n]\n\t"
      "jnz 1b\n\t"
      "vaddps %%zmm1, %%zmm0, %%zmm0\n\t"
      "vmovups %%zmm0, %[out]\n\t"
      "vzeroupper\n\t"
      : [n] "+r"(iters), [out] "=m"(out)
      : [x] "m"(x), [y] "m"(y)
      : "xmm0", "xmm1", "xmm2", "xmm3", "xmm4", "xmm5", "xmm6", "xmm7", "xmm8", "xmm9", "xmm10",
        "xmm11", "xmm12", "xmm13", "xmm14", "xmm15", "xmm16", "xmm17", "cc");
  return out[0];
}

}  // namespace

float fma_loop(int64_t iters) { return fma_loop_avx512(iters); }

double peak_fma_flops(int threads) {
  if (best_isa() != Isa::avx512 || threads < 1) return 0;
  const int64_t iters = 1 << 22;  // 2^22 x 16 x 16 x 2 FLOP: ~10 ms per thread
  double best = 0;
  for (int rep = 0; rep < 5; ++rep) {
    float sink = 0;
    const auto t0 = std::chrono::steady_clock::now();
#pragma omp parallel num_threads(threads) reduction(+ : sink)
    sink += fma_loop_avx512(iters);
    const double s = std::chrono::duration<double>(std::chrono::steady_clock::now() - t0).count();
    if (sink == 12345.f) best += 0;  // keep the result alive
    best = std::max(best, double(threads) * double(iters) * 16 * 16 * 2 / s);
  }
  return best;
}

}  // namespace tmo::k
