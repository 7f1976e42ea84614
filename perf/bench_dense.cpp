// Dense kernel rates (2 OpenMP threads). Targets, read against peak_fma/2 (and for bf16
// products peak_bf16_dot/2 and matmul_bf16_l2) of the same run:
//   matmul_f32 >= 80 % of peak; matmul_bf16 >= 1.6 x matmul_f32; attention >= 50 % of peak.
#include <benchmark/benchmark.h>
#include <omp.h>

#include <cstdlib>
#include <memory>
#include <random>
#include <vector>

#include "bench_util.h"
#include "kernels/kernels.h"

namespace {
using namespace tmo;
using bench::report_rate;
using bench::time_loop;

// 2 threads, or $TMO_BENCH_THREADS (a loaded machine is easier to read single-threaded).
void set_threads() {
  const char* e = std::getenv("TMO_BENCH_THREADS");
  omp_set_num_threads(e && *e ? std::atoi(e) : 2);
}

std::vector<float> rnd(size_t n, uint32_t seed) {
  std::mt19937 g(seed);
  std::uniform_real_distribution<float> u(-1.f, 1.f);
  std::vector<float> v(n);
  for (float& x : v) x = u(g);
  return v;
}

// k_chunks: -1 the CPU's K blocking (k::gemm_k_chunks_default), 0 whole K, 1 K in chunks.
template <class MM>
void matmul(benchmark::State& st, k::WType wt, int k_chunks = -1) {
  set_threads();
  const bool saved = k::gemm_k_chunks();
  if (k_chunks >= 0) k::set_gemm_k_chunks(k_chunks == 1);
  const int64_t M = st.range(0), K = st.range(1), N = st.range(2);
  auto W = rnd(size_t(N * K), 1), X = rnd(size_t(M * K), 2), b = rnd(size_t(N), 3);
  std::vector<float> Y(size_t(M * N));
  k::MatmulDesc d = k::matmul_desc(M, K, N, wt);
  d.bias = true;
  MM mm(d, W.data(), b.data());
  k::set_gemm_k_chunks(saved);
  st.SetLabel(mm.impl_name());
  time_loop(st, [&] { mm.run(X.data(), Y.data(), M); });
  report_rate(st, "FLOP/s", 2.0 * M * K * N);
}
// Native kernels (what the engine runs) and oneDNN's primitive on the same shapes, side by side.
void matmul_f32(benchmark::State& st) { matmul<k::Matmul>(st, k::WType::f32); }
void matmul_bf16(benchmark::State& st) { matmul<k::Matmul>(st, k::WType::bf16); }
void matmul_onednn_f32(benchmark::State& st) { matmul<k::OnednnMatmul>(st, k::WType::f32); }
// Both K blockings of the f32 kernel, whichever the CPU's default is: the measurement that
// chooses it (k::gemm_k_chunks_default).
void matmul_f32_wholek(benchmark::State& st) { matmul<k::Matmul>(st, k::WType::f32, 0); }
void matmul_f32_kc128(benchmark::State& st) { matmul<k::Matmul>(st, k::WType::f32, 1); }
void matmul_onednn_bf16(benchmark::State& st) { matmul<k::OnednnMatmul>(st, k::WType::bf16); }
// As in a network call: the weights come from memory, not cache. Products over 24 distinct
// weight sets (6 to 48 MiB of bf16), run in turn; the rate is per product.
void matmul_bf16_cold(benchmark::State& st) {
  set_threads();
  const int64_t M = st.range(0), K = st.range(1), N = st.range(2), sets = 24;
  auto W = rnd(size_t(N * K), 1), X = rnd(size_t(M * K), 2), b = rnd(size_t(N), 3);
  std::vector<float> Y(size_t(M * N));
  k::MatmulDesc d = k::matmul_desc(M, K, N, k::WType::bf16);
  d.bias = true;
  std::vector<std::unique_ptr<k::Matmul>> mms;
  for (int64_t i = 0; i < sets; ++i) {
    W[size_t(i)] += 1.f;  // a different pack each
    mms.push_back(std::make_unique<k::Matmul>(d, W.data(), b.data()));
  }
  st.SetLabel(mms[0]->impl_name());
  size_t i = 0;
  time_loop(st, [&] { mms[i++ % mms.size()]->run(X.data(), Y.data(), M); });
  report_rate(st, "FLOP/s", 2.0 * M * K * N);
}
BENCHMARK(matmul_bf16_cold)->Args({840, 1024, 3072})->Args({840, 2048, 1024})->UseRealTime();

// The ceiling of the bf16 products with both cores busy: each thread runs its own product
// (the engine's one-thread path inside the benchmark's region) of about two task strips, on
// operands that stay in its L2, the input already in bf16 as the engine's producers leave
// it. matmul_bf16 at the model's shapes is read against this, and this against
// peak_bf16_dot/2: with both cores streaming from their caches the rate falls below the
// register-only peak, which that probe does not show.
void matmul_bf16_l2(benchmark::State& st) {
  set_threads();
  const int64_t M = st.range(0), K = st.range(1), N = st.range(2);
  const int threads = omp_get_max_threads();
  auto W = rnd(size_t(N * K), 1), X = rnd(size_t(M * K), 2), b = rnd(size_t(N), 3);
  k::MatmulDesc d = k::matmul_desc(M, K, N, k::WType::bf16);
  d.bias = true;
  std::vector<std::unique_ptr<k::Matmul>> mms;
  std::vector<std::vector<float>> Ys;
  for (int t = 0; t < threads; ++t) {
    W[size_t(t)] += 1.f;  // a pack of its own
    mms.push_back(std::make_unique<k::Matmul>(d, W.data(), b.data()));
    Ys.emplace_back(size_t(M * N));
    mms.back()->run(X.data(), Ys.back().data(), M);  // leaves bf16(X) in its bf16 input
  }
  st.SetLabel(mms[0]->impl_name());
  const bool bf16_in = mms[0]->bf16_input(nullptr) != nullptr;
  time_loop(st, [&] {
#pragma omp parallel num_threads(threads)
    {
      const int t = omp_get_thread_num();
      for (int rep = 0; rep < 8; ++rep) {
        if (bf16_in)
          mms[size_t(t)]->run_bf16_input(Ys[size_t(t)].data(), M);
        else
          mms[size_t(t)]->run(X.data(), Ys[size_t(t)].data(), M);
      }
    }
  });
  report_rate(st, "FLOP/s", 8.0 * threads * 2.0 * M * K * N);
}
BENCHMARK(matmul_bf16_l2)->Args({96, 1024, 128})->UseRealTime();

// Names: matmul_f32/M/K/N, e.g. matmul_f32/840/1024/3072 (QKV with CFG batch 2); 840/1536/512
// and 840/512/512: LPA's k = 3 and k = 1 convolutions and f products (both persons stacked).
#define TMO_MM_ARGS             \
  Args({840, 1024, 3072})       \
      ->Args({840, 1024, 1024}) \
      ->Args({840, 1024, 2048}) \
      ->Args({840, 2048, 1024}) \
      ->Args({840, 1536, 512})  \
      ->Args({840, 512, 512})   \
      ->UseRealTime()
BENCHMARK(matmul_f32)->TMO_MM_ARGS;
BENCHMARK(matmul_bf16)->TMO_MM_ARGS;
BENCHMARK(matmul_onednn_f32)->TMO_MM_ARGS;
BENCHMARK(matmul_f32_wholek)->Args({840, 1024, 3072})->Args({840, 2048, 1024})->UseRealTime();
BENCHMARK(matmul_f32_kc128)->Args({840, 1024, 3072})->Args({840, 2048, 1024})->UseRealTime();
BENCHMARK(matmul_onednn_bf16)->TMO_MM_ARGS;

// Attention on slices of a fused QKV buffer, zero_attn, key padding (every key valid: the
// models' full-length case). Shapes: TIMotion (B 2, 2T = 420 interleaved tokens, 16 heads
// x 64) and InterGen (B 2, T = 210, 8 heads x 128; its self- and cross-attention alike).
// bf16: the AMX kernel where the CPU has it, else the AVX512-BF16 one, else the f32 kernel again
// (the label says which).
void attention_shape(benchmark::State& st, int64_t N, int64_t H, int64_t dh, bool bf16 = false) {
  set_threads();
  k::AttnDesc d;
  d.bf16 = bf16;
  if (bf16)
    st.SetLabel(k::amx_enabled()    ? "amx_bf16"
                : k::cpu_has_bf16() ? "avx512bf16"
                                    : "f32 (no AVX512-BF16)");
  d.B = 2;
  d.Nq = d.Nk = N;
  d.H = H;
  d.dh = dh;
  d.zero_attn = true;
  const int64_t hd = H * dh;
  d.ldq = d.ldk = d.ldv = 3 * hd;
  std::vector<float> qkv = rnd(size_t(d.B * d.Nq * 3 * hd), 4), o(size_t(d.B * d.Nq * hd));
  const std::vector<int32_t> valid(size_t(d.B), int32_t(N));
  time_loop(st, [&] {
    k::attention(d, qkv.data(), qkv.data() + hd, qkv.data() + 2 * hd, o.data(), valid.data());
  });
  report_rate(st, "FLOP/s", 4.0 * d.B * d.H * d.Nq * d.Nk * d.dh);
}
void attention(benchmark::State& st) { attention_shape(st, 420, 16, 64); }
void attention_intergen(benchmark::State& st) { attention_shape(st, 210, 8, 128); }
void attention_bf16(benchmark::State& st) { attention_shape(st, 420, 16, 64, true); }
void attention_intergen_bf16(benchmark::State& st) { attention_shape(st, 210, 8, 128, true); }
BENCHMARK(attention)->UseRealTime();
BENCHMARK(attention_bf16)->UseRealTime();
BENCHMARK(attention_intergen)->UseRealTime();
BENCHMARK(attention_intergen_bf16)->UseRealTime();

void layernorm(benchmark::State& st) {
  set_threads();
  const int64_t R = 840, C = 1024;
  auto x = rnd(size_t(R * C), 5), g = rnd(size_t(C), 6), b = rnd(size_t(C), 7);
  std::vector<float> y(size_t(R * C));
  time_loop(st, [&] { k::layernorm(x.data(), C, y.data(), C, R, C, g.data(), b.data(), 1e-5f); });
  report_rate(st, "bytes/s", 8.0 * R * C);
}
BENCHMARK(layernorm)->UseRealTime();

void adaln(benchmark::State& st) {
  set_threads();
  const int64_t R = 840, C = 1024;
  auto x = rnd(size_t(R * C), 5), ss = rnd(size_t(2 * 2 * C), 6);
  std::vector<float> y(size_t(R * C));
  time_loop(
      st, [&] { k::adaln(x.data(), C, y.data(), C, R, C, R / 2, ss.data(), 2 * C, 1e-5f, true); });
  report_rate(st, "bytes/s", 8.0 * R * C);
}
BENCHMARK(adaln)->UseRealTime();

void softmax(benchmark::State& st) {
  set_threads();
  const int64_t R = 16 * 420, C = 421;
  auto x = rnd(size_t(R * C), 8);
  time_loop(st, [&] { k::softmax_rows(x.data(), C, R, C); });
  report_rate(st, "bytes/s", 8.0 * R * C);
}
BENCHMARK(softmax)->UseRealTime();

void gelu(benchmark::State& st) {
  set_threads();
  const int64_t R = 840, C = 2048;
  auto x = rnd(size_t(R * C), 9);
  time_loop(st, [&] { k::activation(x.data(), C, R, C, k::Act::gelu); });
  report_rate(st, "bytes/s", 8.0 * R * C);
}
BENCHMARK(gelu)->UseRealTime();

}  // namespace
