// peak_fma: a register-resident FMA loop (kernels/peak.cpp), the machine's float32 peak in this
// same run, so every other rate can be read as a fraction of it; 1 or 2 OpenMP threads.
// peak_bf16_dot: the same with VDPBF16PS (AVX512-BF16), the bound of the bf16 products.
#include <benchmark/benchmark.h>
#include <omp.h>

#include "kernels/kernels.h"

namespace {

// `threads` OpenMP threads each run loop(iters); every iteration is 16 x 16 instructions of
// flops_per_insn FLOP.
void peak(benchmark::State& st, float (*loop)(int64_t), double flops_per_insn) {
  const int threads = int(st.range(0));
  const int64_t iters = 1 << 20;
  float sink = 0;
  for (auto _ : st) {
#pragma omp parallel num_threads(threads) reduction(+ : sink)
    sink += loop(iters);
  }
  benchmark::DoNotOptimize(sink);
  const double flops = double(threads) * double(iters) * 16 * 16 * flops_per_insn;
  st.counters["FLOP/s"] = benchmark::Counter(flops, benchmark::Counter::kIsIterationInvariantRate);
}

void peak_fma(benchmark::State& st) {
  if (tmo::k::best_isa() != tmo::k::Isa::avx512) return st.SkipWithError("no AVX-512");
  peak(st, tmo::k::fma_loop, 2);
}
BENCHMARK(peak_fma)->Arg(1)->Arg(2)->UseRealTime();

void peak_bf16_dot(benchmark::State& st) {
  if (!tmo::k::cpu_has_bf16()) return st.SkipWithError("no AVX512-BF16");
  peak(st, tmo::k::bf16_dot_loop, 4);
}
BENCHMARK(peak_bf16_dot)->Arg(1)->Arg(2)->UseRealTime();

}  // namespace
