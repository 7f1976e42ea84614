// The sequence kernels at the sizes of the models (two threads): the layout copies in bytes/s,
// the recurrences in FLOP/s. Argument 0 of every benchmark is the ISA path (0 scalar/SSE2,
// 1 AVX2, 2 AVX-512; clamped to what the CPU has, the label says which ran).
#include <benchmark/benchmark.h>
#include <omp.h>

#include <random>
#include <vector>

#include "bench_util.h"
#include "kernels/kernels.h"

namespace {

using tmo::bench::report_rate;
using tmo::bench::time_loop;
using tmo::k::Isa;

std::vector<float> rnd(size_t n, float lo = -1.f, float hi = 1.f) {
  std::mt19937 g(7);
  std::uniform_real_distribution<float> d(lo, hi);
  std::vector<float> v(n);
  for (auto& x : v) x = d(g);
  return v;
}

void setup(benchmark::State& st) {
  tmo::k::set_isa(static_cast<Isa>(st.range(0)));
  omp_set_num_threads(2);
  st.SetLabel(tmo::k::isa_name(tmo::k::isa()));
}
void isa_args(benchmark::internal::Benchmark* b) {
  for (int i = 0; i <= 2; ++i) b->Arg(i);
  b->Unit(benchmark::kMicrosecond)->UseRealTime();
}
// Argument 1 too: a flag, 0 or 1 (named by ArgNames).
void isa_flag_args(benchmark::internal::Benchmark* b) {
  b->ArgsProduct({{0, 1, 2}, {0, 1}})->Unit(benchmark::kMicrosecond)->UseRealTime();
}

// (B, T, C) = (2, 210, 512): the per-person sequences of the interleaved (2, 420, 1024)
constexpr int64_t kB = 2, kT = 210, kC = 512;

void BM_interleave(benchmark::State& st) {
  setup(st);
  auto a = rnd(kB * kT * kC), b = rnd(kB * kT * kC);
  std::vector<float> X(size_t(kB * 2 * kT * 2 * kC));
  time_loop(st, [&] { tmo::k::interleave(a.data(), kC, b.data(), kC, X.data(), kB, kT, kC); });
  // reads a, b; writes X (twice their size)
  st.SetBytesProcessed(st.iterations() * int64_t(a.size() * 2 + X.size()) * 4);
}
BENCHMARK(BM_interleave)->Apply(isa_args);

void BM_split_sum(benchmark::State& st) {
  setup(st);
  auto X = rnd(size_t(kB * 2 * kT * 2 * kC));
  std::vector<float> a(size_t(kB * kT * kC)), b(a.size());
  time_loop(st, [&] { tmo::k::split_sum(X.data(), a.data(), kC, b.data(), kC, kB, kT, kC); });
  st.SetBytesProcessed(st.iterations() * int64_t(X.size() + a.size() * 2) * 4);
}
BENCHMARK(BM_split_sum)->Apply(isa_args);

// RWKV: (B, N, D) = (2, 420, 1024), 16 heads of 64
constexpr int64_t kN = 420, kD = 1024, kHs = 64;

void BM_token_shift(benchmark::State& st) {
  setup(st);
  auto x = rnd(size_t(kB * kN * kD));
  std::vector<float> y(x.size());
  time_loop(st, [&] { tmo::k::token_shift(x.data(), kD, y.data(), kD, kB, kN, kD, kHs, 1); });
  st.SetBytesProcessed(st.iterations() * int64_t(x.size() * 2) * 4);
}
BENCHMARK(BM_token_shift)->Apply(isa_args);

// range(1): 1 = bidirectional. ~4 N D hs FLOP per direction (r.S and the state update).
void BM_wkv6(benchmark::State& st) {
  setup(st);
  const bool bidi = st.range(1) != 0;
  const size_t n = size_t(kB * kN * kD);
  auto r = rnd(n), k = rnd(n), v = rnd(n), w = rnd(n, -3.f, 0.5f), u = rnd(kD);
  std::vector<float> y(n);
  time_loop(st, [&] {
    tmo::k::wkv6(r.data(), kD, k.data(), kD, v.data(), kD, w.data(), kD, u.data(), y.data(), kD, kB,
                 kN, kD, kHs, bidi);
  });
  report_rate(st, "FLOP/s", 4.0 * kB * kN * kD * kHs * (bidi ? 2 : 1));
}
BENCHMARK(BM_wkv6)->Apply(isa_flag_args)->ArgNames({"isa", "bidi"});

// Mamba: (B, N, d_inner, d_state) = (2, 420, 2048, 16); range(1): 1 = reverse.
// ~6 N d_inner d_state FLOP (exp argument, state update, output) per direction.
constexpr int64_t kDi = 2048, kS = 16;

void BM_selective_scan(benchmark::State& st) {
  setup(st);
  tmo::k::ScanDesc d;
  d.B = kB, d.N = kN, d.d_inner = kDi, d.d_state = kS, d.reverse = st.range(1) != 0;
  const size_t n = size_t(kB * kN * kDi), m = size_t(kB * kN * kS);
  auto u = rnd(n), delta = rnd(n, -4.f, 1.f), z = rnd(n), Bm = rnd(m), Cm = rnd(m);
  auto dtb = rnd(kDi), Dk = rnd(kDi), A = rnd(size_t(kDi * kS), -16.f, -1.f);
  std::vector<float> y(n);
  time_loop(st, [&] {
    tmo::k::selective_scan(d, u.data(), delta.data(), dtb.data(), A.data(), Bm.data(), Cm.data(),
                           Dk.data(), z.data(), y.data());
  });
  report_rate(st, "FLOP/s", 6.0 * kB * kN * kDi * kS);
}
BENCHMARK(BM_selective_scan)->Apply(isa_flag_args)->ArgNames({"isa", "reverse"});

// Mamba's conv1d: (B, N, C) = (2, 420, 2048), kernel 4, SiLU.
void BM_dwconv_causal(benchmark::State& st) {
  setup(st);
  const size_t n = size_t(kB * kN * kDi);
  auto x = rnd(n), W = rnd(size_t(kDi * 4)), bias = rnd(kDi);
  std::vector<float> y(n);
  time_loop(st, [&] {
    tmo::k::dwconv_causal(x.data(), kDi, y.data(), kDi, kB, kN, kDi, W.data(), 4, bias.data(), true,
                          false);
  });
  st.SetBytesProcessed(st.iterations() * int64_t(n * 2) * 4);
}
BENCHMARK(BM_dwconv_causal)->Apply(isa_args);

}  // namespace
