// What the microbenchmarks share: the timed loop and the rate counters.
#pragma once
#include <benchmark/benchmark.h>

namespace tmo::bench {

// Runs op once per benchmark iteration; its stores are kept (ClobberMemory).
template <class F>
void time_loop(benchmark::State& st, F&& op) {
  for (auto _ : st) {
    op();
    benchmark::ClobberMemory();
  }
}

// Reports `per_run` (FLOP, bytes, ...) of every iteration as a rate, in counter `name`.
inline void report_rate(benchmark::State& st, const char* name, double per_run) {
  st.counters[name] = benchmark::Counter(per_run, benchmark::Counter::kIsIterationInvariantRate);
}

}  // namespace tmo::bench
