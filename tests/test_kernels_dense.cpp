// The dense kernels against plain double-precision references (support/ref_dense.h), on odd
// shapes, strided operands, every epilogue, each ISA path the CPU has, 1 and 2 threads; and
// each matrix-product microkernel of the kernel table directly (Microkernels.*).
#include <omp.h>

#include <algorithm>
#include <cmath>
#include <limits>
#include <functional>
#include <string>
#include <vector>

#include "kernels/dispatch.h"
#include "kernels/kernels.h"
#include "support/alloc_counter.h"
#include "support/each_config.h"
#include "support/ref_dense.h"
#include "support/support.h"

using namespace tmo;
using namespace tmo::test;
using k::Act;

namespace {

const Act kActs[] = {Act::none, Act::gelu,    Act::silu,    Act::quick_gelu,
                     Act::relu, Act::relu_sq, Act::sigmoid, Act::tanh};
const char* act_name(Act a) {
  const char* n[] = {"none", "gelu", "silu", "quick_gelu", "relu", "relu_sq", "sigmoid", "tanh"};
  return n[int(a)];
}

// each_config (support/each_config.h): every ISA path, 1 and 2 threads, optionally AMX.

// Column block (rows x cols) of a strided matrix, as a dense vector.
std::vector<float> block(const float* p, int64_t ld, int64_t rows, int64_t cols) {
  std::vector<float> v(size_t(rows * cols));
  for (int64_t r = 0; r < rows; ++r)
    for (int64_t c = 0; c < cols; ++c) v[size_t(r * cols + c)] = p[r * ld + c];
  return v;
}

float bf16r(float x) { return k::bf16_to_f32(k::f32_to_bf16(x)); }

// The kernels' ISA, AMX switch and OpenMP thread count as they were, restored at scope exit
// (also when an ASSERT returns early).
struct KernelState {
  k::Isa isa = k::isa();
  bool amx = k::amx_enabled();
  int threads = omp_get_max_threads();
  ~KernelState() {
    k::set_isa(isa);
    k::set_amx(amx || !k::cpu_has_amx());
    omp_set_num_threads(threads);
  }
};

// b is x rounded to bf16 (nearest even), where a subnormal x may also become the zero of its
// sign (AVX512-BF16's conversion treats subnormal inputs as zero).
bool is_bf16_of(uint16_t b, float x) {
  if (b == k::f32_to_bf16(x)) return true;
  return std::fpclassify(x) == FP_SUBNORMAL && b == (std::signbit(x) ? 0x8000 : 0);
}

}  // namespace

// ------------------------------------------------------------------ matmul f32
struct MMShape {
  int64_t M, K, N;
};
const MMShape kShapes[] = {{1, 1, 1},     {1, 7, 33},    {2, 33, 7},  {37, 100, 33},
                           {13, 64, 130}, {50, 200, 64}, {7, 16, 100}};

TEST(Matmul, F32EveryEpilogueAndShape) {
  each_config([] {
    for (const MMShape& s : kShapes)
      for (Act act : kActs)
        for (int variant = 0; variant < 3; ++variant) {  // 0 plain, 1 bias, 2 bias + residual
          SCOPED_TRACE("M " + std::to_string(s.M) + " K " + std::to_string(s.K) + " N " +
                       std::to_string(s.N) + " act " + act_name(act) + " variant " +
                       std::to_string(variant));
          const uint32_t seed = uint32_t(s.M * 131 + s.K * 7 + s.N + variant);
          auto W = random_floats(size_t(s.N * s.K), seed);
          auto bias = random_floats(size_t(s.N), seed + 1);
          auto X = random_floats(size_t(s.M * s.K), seed + 2);
          auto R = random_floats(size_t(s.M * s.N), seed + 3);
          k::MatmulDesc d = k::matmul_desc(s.M + 3, s.K, s.N);
          d.bias = variant >= 1;
          d.act = act;
          d.residual = variant == 2;
          k::Matmul mm(d, W.data(), d.bias ? bias.data() : nullptr);
          std::vector<float> Y(size_t(s.M * s.N), -7.f);
          mm.run(X.data(), Y.data(), s.M, d.residual ? R.data() : nullptr);
          auto ref = ref_matmul(X.data(), s.K, W.data(), d.bias ? bias.data() : nullptr, s.M, s.K,
                                s.N, act, d.residual ? R.data() : nullptr, s.N);
          EXPECT_LT(rel_err(Y, ref), 1e-5);
        }
  });
}

// f32, and bf16 against the product of the bf16-rounded inputs (see the bound below).
TEST(Matmul, StridedAndInPlaceResidual) {
  each_config(
      [] {
        for (k::WType wt : {k::WType::f32, k::WType::bf16}) {
          SCOPED_TRACE(wt == k::WType::bf16 ? "bf16" : "f32");
          const int64_t M = 37, K = 70, N = 45, ldx = 101, ldy = 77;
          auto W = random_floats(size_t(N * K), 1);
          auto bias = random_floats(size_t(N), 2);
          auto Xbuf = random_floats(size_t(M * ldx), 3);
          auto Ybuf = random_floats(size_t(M * ldy), 4);  // holds R in columns 5..5+N
          const float* X = Xbuf.data() + 9;               // a column slice
          float* Y = Ybuf.data() + 5;
          auto R = block(Y, ldy, M, N);
          auto untouched = Ybuf;
          k::MatmulDesc d = k::matmul_desc(M, K, N, wt);
          d.ldx = ldx;
          d.ldy = ldy;
          d.bias = true;
          d.act = Act::gelu;
          d.residual = true;  // R aliases Y
          k::Matmul mm(d, W.data(), bias.data());
          mm.run(X, Y, M - 1, Y);  // M < max_M
          std::vector<float> Xin(X, X + (M - 1) * ldx), Win = W;
          if (wt == k::WType::bf16) {
            for (float& v : Xin) v = bf16r(v);
            for (float& v : Win) v = bf16r(v);
          }
          auto ref = ref_matmul(Xin.data(), ldx, Win.data(), bias.data(), M - 1, K, N, Act::gelu,
                                R.data(), N);
          EXPECT_LT(rel_err(block(Y, ldy, M - 1, N), ref), 1e-5);
          // nothing outside the (M-1) x N block was written
          for (int64_t r = 0; r < M; ++r)
            for (int64_t c = 0; c < ldy; ++c) {
              const bool inside = r < M - 1 && c >= 5 && c < 5 + N;
              if (!inside && r * ldy + c < int64_t(Ybuf.size())) {
                ASSERT_EQ(Ybuf[size_t(r * ldy + c)], untouched[size_t(r * ldy + c)])
                    << r << "," << c;
              }
            }
          Ybuf = untouched;
        }
      },
      /*amx=*/true);
}

// bf16: inputs are rounded to bf16 (8 significant bits: relative rounding error <= 2^-8
// each), so a product x w carries relative error <= (1 + 2^-8)^2 - 1 < 2^-7 * 1.002, and the
// sum's error is bounded by 2^-7 * 1.002 * sum_k |x_k w_k|, plus float32 accumulation
// (<= K * 2^-24 * sum |x w|) and the bias rounding (none: bias stays f32). GELU's slope
// is below 1.13, so the bound is multiplied by 1.13 after it. Checked element-wise, and
// the result must also match, to float32 accuracy, the product of the rounded inputs.
// A bf16 product's operands for shape s: W, bias, X in [-3, 3], R (drawn from seed .. seed + 3).
struct Bf16Product {
  std::vector<float> W, bias, X, R;
  k::MatmulDesc d;
};
Bf16Product bf16_product(const MMShape& s, Act act, bool residual, uint32_t seed) {
  Bf16Product o;
  o.W = random_floats(size_t(s.N * s.K), uint32_t(s.K) + seed);
  o.bias = random_floats(size_t(s.N), seed + 1);
  o.X = random_floats(size_t(s.M * s.K), uint32_t(s.M) + seed + 2, -3.f, 3.f);
  o.R = random_floats(size_t(s.M * s.N), seed + 3);
  o.d = k::matmul_desc(s.M, s.K, s.N, k::WType::bf16);
  o.d.bias = true;
  o.d.act = act;
  o.d.residual = residual;
  return o;
}

TEST(Matmul, Bf16WithinDerivedBound) {
  each_config(
      [] {
        for (const MMShape& s : kShapes)
          for (Act act : {Act::none, Act::gelu}) {
            SCOPED_TRACE("M " + std::to_string(s.M) + " K " + std::to_string(s.K) + " N " +
                         std::to_string(s.N) + " act " + act_name(act));
            const Bf16Product o = bf16_product(s, act, true, 11);
            const std::vector<float>&W = o.W, &bias = o.bias, &X = o.X, &R = o.R;
            k::Matmul mm(o.d, W.data(), bias.data());
            std::vector<float> Y(size_t(s.M * s.N));
            mm.run(X.data(), Y.data(), s.M, R.data());
            auto ref =
                ref_matmul(X.data(), s.K, W.data(), bias.data(), s.M, s.K, s.N, act, R.data(), s.N);
            const double slope = act == Act::gelu ? 1.13 : 1.0;
            for (int64_t m = 0; m < s.M; ++m)
              for (int64_t n = 0; n < s.N; ++n) {
                double sabs = 0;
                for (int64_t kk = 0; kk < s.K; ++kk)
                  sabs += std::fabs(double(X[size_t(m * s.K + kk)]) * W[size_t(n * s.K + kk)]);
                const double bound =
                    slope * (1.002 * std::ldexp(1.0, -7) + s.K * std::ldexp(1.0, -24)) * sabs +
                    1e-6;
                ASSERT_LE(std::fabs(Y[size_t(m * s.N + n)] - ref[size_t(m * s.N + n)]), bound)
                    << "m " << m << " n " << n;
              }
            std::vector<float> Xr(X.size()), Wr(W.size());
            for (size_t i = 0; i < X.size(); ++i) Xr[i] = bf16r(X[i]);
            for (size_t i = 0; i < W.size(); ++i) Wr[i] = bf16r(W[i]);
            auto ref_r = ref_matmul(Xr.data(), s.K, Wr.data(), bias.data(), s.M, s.K, s.N, act,
                                    R.data(), s.N);
            EXPECT_LT(rel_err(Y, ref_r), 1e-5);
          }
      },
      /*amx=*/true);
}

// run_to_bf16 writes what the conversion of run's Y would: bf16(Y) rounded to nearest even,
// the consumer's padding columns zeroed, from X or from a filled bf16_input; every epilogue
// the models use, odd M (the 6-row strips' remainder) and N (a partial last panel).
TEST(Matmul, Bf16OutputIsTheRoundedProduct) {
  each_config(
      [] {
        for (const MMShape& s : kShapes)
          for (Act act : {Act::none, Act::gelu, Act::silu})
            for (bool residual : {false, true}) {
              SCOPED_TRACE("M " + std::to_string(s.M) + " K " + std::to_string(s.K) + " N " +
                           std::to_string(s.N) + " act " + act_name(act));
              const Bf16Product o = bf16_product(s, act, residual, 21);
              const std::vector<float>&X = o.X, &R = o.R;
              k::Matmul mm(o.d, o.W.data(), o.bias.data());
              const int64_t ldyb = s.N + 3;
              std::vector<uint16_t> Yb(size_t(s.M * ldyb), 0xffff);
              if (!mm.bf16_output()) {
                EXPECT_THROW(mm.run_to_bf16(X.data(), Yb.data(), ldyb, s.M, R.data()), Error);
                continue;
              }
              std::vector<float> Y(size_t(s.M * s.N));
              mm.run(X.data(), Y.data(), s.M, R.data());
              for (bool filled : {false, true}) {
                std::fill(Yb.begin(), Yb.end(), uint16_t(0xffff));
                if (filled) {  // the input as a producer would leave it (K's padding zero)
                  int64_t ld = 0;
                  uint16_t* xb = mm.bf16_input(&ld);
                  ASSERT_NE(xb, nullptr);
                  for (int64_t m = 0; m < s.M; ++m)
                    for (int64_t kk = 0; kk < ld; ++kk)
                      xb[m * ld + kk] = kk < s.K ? k::f32_to_bf16(X[size_t(m * s.K + kk)]) : 0;
                }
                mm.run_to_bf16(filled ? nullptr : X.data(), Yb.data(), ldyb, s.M, R.data());
                for (int64_t m = 0; m < s.M; ++m)
                  for (int64_t n = 0; n < ldyb; ++n) {
                    const uint16_t got = Yb[size_t(m * ldyb + n)];
                    if (n < s.N)
                      ASSERT_TRUE(is_bf16_of(got, Y[size_t(m * s.N + n)]))
                          << "m " << m << " n " << n << " filled " << filled << ": " << got;
                    else
                      ASSERT_EQ(got, 0) << "m " << m << " padding " << n;
                  }
              }
            }
      },
      /*amx=*/true);
}

TEST(Matmul, RejectsBadArguments) {
  k::MatmulDesc d = k::matmul_desc(4, 3, 2);
  std::vector<float> W(6, 1.f), X(12, 1.f), Y(8);
  k::Matmul mm(d, W.data(), nullptr);
  EXPECT_THROW(mm.run(X.data(), Y.data(), 5), Error);
  d.K = 0;
  EXPECT_THROW(k::Matmul(d, W.data(), nullptr), Error);
}

// An embedder may call the kernels from its own OpenMP region, one product per thread (two
// contexts under `omp parallel`): each call then runs alone on its thread. Its loops must not
// bind to the caller's team, which would hand half of one thread's rows to the other thread's
// loop and leave them unwritten in both.
TEST(Matmul, EachThreadOfACallersRegionRunsItsOwnProduct) {
  KernelState restore;
  for (k::WType wt : {k::WType::f32, k::WType::bf16}) {
    SCOPED_TRACE(wt == k::WType::bf16 ? "bf16" : "f32");
    const int64_t M = 97, K = 96, N = 200;  // several row and panel tasks, above the size test
    auto W = random_floats(size_t(N * K), 31);
    k::Matmul mm(k::matmul_desc(M, K, N, wt), W.data(), nullptr);
    k::Matmul mm2(k::matmul_desc(M, K, N, wt), W.data(), nullptr);
    const k::Matmul* mms[2] = {&mm, &mm2};
    std::vector<float> X[2] = {random_floats(size_t(M * K), 32), random_floats(size_t(M * K), 33)};
    std::vector<float> Y[2] = {std::vector<float>(size_t(M * N), -7.f),
                               std::vector<float>(size_t(M * N), -7.f)};
    int team = 0;
#pragma omp parallel num_threads(2)
    {
      const int t = omp_get_thread_num();
      if (t == 0) team = omp_get_num_threads();
      if (t < 2) mms[t]->run(X[t].data(), Y[t].data(), M);
    }
    ASSERT_EQ(team, 2) << "the region did not get two threads";
    for (int t = 0; t < 2; ++t) {
      std::vector<float> Xr = X[t], Wr = W;
      if (wt == k::WType::bf16) {  // against the product of the rounded inputs (bound above)
        for (float& x : Xr) x = bf16r(x);
        for (float& w : Wr) w = bf16r(w);
      }
      auto ref = ref_matmul(Xr.data(), K, Wr.data(), nullptr, M, K, N, Act::none, nullptr, N);
      EXPECT_LT(rel_err(Y[t], ref), 1e-5) << "thread " << t;
    }
  }
}

// The same for attention (its tasks over heads and query blocks).
TEST(Attention, EachThreadOfACallersRegionRunsItsOwnCall) {
  KernelState restore;
  k::AttnDesc d;
  d.B = 2;
  d.Nq = d.Nk = 37;
  d.H = 4;
  d.dh = 32;
  const size_t n = size_t(d.B * d.Nq * d.H * d.dh);
  std::vector<float> q[2], kk[2], v[2], o[2];
  for (int t = 0; t < 2; ++t) {
    q[t] = random_floats(n, 40 + 3 * t);
    kk[t] = random_floats(n, 41 + 3 * t);
    v[t] = random_floats(n, 42 + 3 * t);
    o[t].assign(n, -7.f);
  }
#pragma omp parallel num_threads(2)
  {
    const int t = omp_get_thread_num();
    if (t < 2) k::attention(d, q[t].data(), kk[t].data(), v[t].data(), o[t].data(), nullptr);
  }
  for (int t = 0; t < 2; ++t) {
    auto ref = ref_attention(d, q[t].data(), kk[t].data(), v[t].data(), nullptr);
    EXPECT_LT(rel_err(o[t], ref), 1e-5) << "thread " << t;
  }
}

// ------------------------------------------------------------------ allocations
TEST(AllocCounter, CountsNewAndMalloc) {
  // volatile sinks: the compiler may not elide these allocations
  static int* volatile ip;
  static void* volatile vp;
  int64_t after_new, after_malloc;
  {
    AllocCounter c;
    ip = new int(3);
    delete ip;
    after_new = c.count();
    vp = std::malloc(16);
    std::free(vp);
    after_malloc = c.count();
  }
  EXPECT_EQ(after_new, 1);
  EXPECT_EQ(after_malloc, AllocCounter::counts_malloc() ? 2 : 1);
}

TEST(Matmul, RunMakesNoHeapAllocationAfterWarmUp) {
  for (k::WType wt : {k::WType::f32, k::WType::bf16})
    for (int t : {1, 2}) {
      omp_set_num_threads(t);
      const int64_t M = 420, K = 256, N = 300;
      auto W = random_floats(size_t(N * K), 5);
      auto X = random_floats(size_t(M * K), 6);
      std::vector<float> Y(size_t(M * N), 0.f);
      k::MatmulDesc d = k::matmul_desc(M, K, N, wt);
      d.act = Act::gelu;
      d.residual = true;
      k::Matmul mm(d, W.data(), nullptr);
      mm.run(X.data(), Y.data(), M, Y.data());  // warm-up (OpenMP team, thread stacks)
      mm.run(X.data(), Y.data(), 1, Y.data());
      AllocCounter c;
      for (int i = 0; i < 50; ++i) mm.run(X.data(), Y.data(), i % 2 ? M : 1, Y.data());
      EXPECT_EQ(c.count(), 0) << "threads " << t << " bf16 " << (wt == k::WType::bf16);
    }
  omp_set_num_threads(2);
}

// f32 and bf16 (the AMX kernel where the CPU has it; its scratch is its own).
TEST(Attention, NoHeapAllocationAfterWarmUp) {
  for (bool bf16 : {false, true}) {
    k::AttnDesc d;
    d.B = 2;
    d.Nq = d.Nk = 100;
    d.H = 4;
    d.dh = 64;
    d.zero_attn = true;
    d.bf16 = bf16;
    const size_t n = size_t(d.B * d.Nq * d.H * d.dh);
    auto q = random_floats(n, 1), kk = random_floats(n, 2), v = random_floats(n, 3);
    std::vector<float> o(n);
    k::attention(d, q.data(), kk.data(), v.data(), o.data(), nullptr);
    AllocCounter c;
    for (int i = 0; i < 10; ++i) k::attention(d, q.data(), kk.data(), v.data(), o.data(), nullptr);
    EXPECT_EQ(c.count(), 0) << "bf16 " << bf16;
  }
}

// ------------------------------------------------------------------ norms
TEST(Norms, LayerNorm) {
  each_config([] {
    for (int64_t rows : {1, 2, 37})
      for (int64_t C : {1, 7, 33, 100, 1024})
        for (int affine = 0; affine < 2; ++affine) {
          SCOPED_TRACE("rows " + std::to_string(rows) + " C " + std::to_string(C));
          const int64_t ld = C + 3;
          auto x = random_floats(size_t(rows * ld), uint32_t(rows + C), -2.f, 5.f);
          auto g = random_floats(size_t(C), 1), b = random_floats(size_t(C), 2);
          const float* gp = affine ? g.data() : nullptr;
          const float* bp = affine ? b.data() : nullptr;
          auto ref = ref_layernorm(x.data(), ld, rows, C, gp, bp, 1e-5);
          std::vector<float> y(size_t(rows * C));
          k::layernorm(x.data(), ld, y.data(), C, rows, C, gp, bp, 1e-5f);
          EXPECT_LT(rel_err(y, ref), 1e-5);
          k::layernorm(x.data(), ld, x.data(), ld, rows, C, gp, bp, 1e-5f);  // in place
          EXPECT_LT(rel_err(block(x.data(), ld, rows, C), ref), 1e-5);
        }
  });
}

TEST(Norms, AdaLN) {
  each_config([] {
    for (int64_t rows : {1, 2, 37})
      for (int64_t C : {7, 33, 512})
        for (bool silu : {false, true}) {
          const int64_t per = rows == 37 ? 19 : 1, items = (rows + per - 1) / per,
                        ld_ss = 2 * C + 5;
          auto x = random_floats(size_t(rows * C), uint32_t(C), -3.f, 3.f);
          auto ss = random_floats(size_t(items * ld_ss), 9);
          auto ref = ref_adaln(x.data(), C, rows, C, per, ss.data(), ld_ss, 1e-6, silu);
          std::vector<float> y(size_t(rows * C));
          k::adaln(x.data(), C, y.data(), C, rows, C, per, ss.data(), ld_ss, 1e-6f, silu);
          EXPECT_LT(rel_err(y, ref), 1e-5) << rows << " " << C << " " << silu;
        }
  });
}

// adaln_bf16 writes bf16(adaln(x)) rounded to nearest even, the padding columns zeroed.
TEST(Norms, AdaLNBf16IsTheRoundedAdaLN) {
  each_config([] {
    for (int64_t rows : {1, 2, 37})
      for (int64_t C : {7, 33, 512})
        for (bool silu : {false, true}) {
          const int64_t per = rows == 37 ? 19 : 1, items = (rows + per - 1) / per,
                        ld_ss = 2 * C + 5, ldyb = C + 5;
          auto x = random_floats(size_t(rows * C), uint32_t(C + 1), -3.f, 3.f);
          auto ss = random_floats(size_t(items * ld_ss), 19);
          std::vector<uint16_t> yb(size_t(rows * ldyb), 0xffff);
          if (!k::adaln_bf16_supported(C)) {
            EXPECT_THROW(k::adaln_bf16(x.data(), C, yb.data(), ldyb, rows, C, per, ss.data(), ld_ss,
                                       1e-6f, silu),
                         Error);
            continue;
          }
          std::vector<float> y(size_t(rows * C));
          k::adaln(x.data(), C, y.data(), C, rows, C, per, ss.data(), ld_ss, 1e-6f, silu);
          k::adaln_bf16(x.data(), C, yb.data(), ldyb, rows, C, per, ss.data(), ld_ss, 1e-6f, silu);
          for (int64_t r = 0; r < rows; ++r)
            for (int64_t c = 0; c < ldyb; ++c)
              ASSERT_TRUE(c < C ? is_bf16_of(yb[size_t(r * ldyb + c)], y[size_t(r * C + c)])
                                : yb[size_t(r * ldyb + c)] == 0)
                  << rows << " " << C << " " << silu << " r " << r << " c " << c;
        }
  });
  EXPECT_FALSE(k::adaln_bf16_supported(k::kAdaLnBf16MaxC + 1));
}

TEST(Norms, GroupNorm) {
  each_config([] {
    for (int64_t rows : {1, 2, 37})
      for (auto [C, G] : {std::pair<int64_t, int64_t>{256, 4}, {33, 3}, {7, 1}, {64, 64}}) {
        auto x = random_floats(size_t(rows * C), uint32_t(C + G), -1.f, 4.f);
        auto g = random_floats(size_t(C), 3), b = random_floats(size_t(C), 4);
        auto ref = ref_groupnorm(x.data(), C, rows, C, G, g.data(), b.data(), 64e-5);
        std::vector<float> y(size_t(rows * C));
        k::groupnorm(x.data(), C, y.data(), C, rows, C, G, g.data(), b.data(), 64e-5f);
        EXPECT_LT(rel_err(y, ref), 1e-5) << rows << " " << C << " " << G;
      }
  });
  std::vector<float> x(10);
  EXPECT_THROW(k::groupnorm(x.data(), 10, x.data(), 10, 1, 10, 3, nullptr, nullptr, 1e-5f), Error);
}

// ------------------------------------------------------------------ element-wise
TEST(Elementwise, ActivationMulActAxpbyAddRow) {
  each_config([] {
    for (int64_t rows : {1, 2, 37})
      for (int64_t cols : {1, 7, 33, 100}) {
        const int64_t ld = cols + 2;
        auto x = random_floats(size_t(rows * ld), uint32_t(cols), -6.f, 6.f);
        auto g = random_floats(size_t(rows * ld), uint32_t(cols + 1), -6.f, 6.f);
        for (Act act : kActs) {
          std::vector<float> ref(size_t(rows * cols)), ref2(size_t(rows * cols));
          for (int64_t r = 0; r < rows; ++r)
            for (int64_t c = 0; c < cols; ++c) {
              ref[size_t(r * cols + c)] = float(ref_act(x[size_t(r * ld + c)], act));
              ref2[size_t(r * cols + c)] =
                  float(x[size_t(r * ld + c)] * ref_act(g[size_t(r * ld + c)], act));
            }
          auto y = x;
          k::activation(y.data(), ld, rows, cols, act);
          EXPECT_LT(rel_err(block(y.data(), ld, rows, cols), ref), 1e-5) << act_name(act);
          std::vector<float> z(size_t(rows * cols));
          k::mul_act(x.data(), ld, g.data(), ld, z.data(), cols, rows, cols, act);
          EXPECT_LT(rel_err(z, ref2), 1e-5) << act_name(act);
        }
        // axpby in place on a, add_row in place
        std::vector<float> ref(size_t(rows * cols)), ref2(size_t(rows * cols));
        for (int64_t r = 0; r < rows; ++r)
          for (int64_t c = 0; c < cols; ++c) {
            ref[size_t(r * cols + c)] =
                float(0.7 * x[size_t(r * ld + c)] - 1.3 * double(g[size_t(r * ld + c)]));
            ref2[size_t(r * cols + c)] = x[size_t(r * ld + c)] + g[size_t(c)];
          }
        auto a = x;
        k::axpby(0.7f, a.data(), ld, -1.3f, g.data(), ld, a.data(), ld, rows, cols);
        EXPECT_LT(rel_err(block(a.data(), ld, rows, cols), ref), 1e-5);
        auto b = x;
        k::add_row(b.data(), ld, g.data(), b.data(), ld, rows, cols);
        EXPECT_LT(rel_err(block(b.data(), ld, rows, cols), ref2), 1e-6);
      }
  });
}

// GELU's erf is Abramowitz & Stegun 7.1.26 (act.h), whose error is at most 1.5e-7, so Phi's is
// 0.75e-7; the float evaluation of h = E/2 <= 1/2 adds about 10 ulps of 1/2 (3e-7) and
// 1 - h one more rounding. Bound: |gelu - exact| <= 5e-7 |x| + 2^-23 |exact|, on a dense grid
// over [-12, 12] (both tails and the branch at 0), every ISA path. Measured: 0.40 of the bound
// at worst. The tanh approximation (errors near 5e-4) or a mistyped coefficient fails it.
TEST(Elementwise, GeluWithinAbramowitzStegunBound) {
  each_config([] {
    const int64_t n = 24001;
    std::vector<float> x(static_cast<size_t>(n));
    for (int64_t i = 0; i < n; ++i) x[size_t(i)] = -12.f + 24.f * float(i) / float(n - 1);
    x[0] = -0.f, x[1] = 1e-30f, x[2] = -1e-30f;
    auto y = x;
    k::activation(y.data(), n, 1, n, Act::gelu);
    for (int64_t i = 0; i < n; ++i) {
      const double xi = x[size_t(i)], exact = ref_act(xi, Act::gelu);
      const double err = std::fabs(double(y[size_t(i)]) - exact);
      const double bound = 5e-7 * std::fabs(xi) + 0x1p-23 * std::fabs(exact);
      ASSERT_LE(err, bound) << "x " << xi << " gelu " << y[size_t(i)] << " exact " << exact;
    }
    // past the grid: gelu(x) = x for large x, -0 for large -x; inf and NaN as in the formula
    const float inf = std::numeric_limits<float>::infinity();
    const float sp[7] = {1e30f, -1e30f, 3e38f, -3e38f, inf, -inf, std::nanf("")};
    const float want[7] = {1e30f, 0.f, 3e38f, 0.f, inf, 0.f, 0.f};  // 0: NaN for the last two
    std::vector<float> z(35);  // 5 of each: through the vector loop and the tail
    for (size_t i = 0; i < z.size(); ++i) z[i] = sp[i % 7];
    k::activation(z.data(), 35, 1, 35, Act::gelu);
    for (size_t i = 0; i < z.size(); ++i) {
      SCOPED_TRACE("x " + std::to_string(sp[i % 7]) + " at " + std::to_string(i));
      if (i % 7 >= 5)  // -inf * Phi(-inf) = -inf * 0, and NaN
        EXPECT_TRUE(std::isnan(z[i]));
      else
        EXPECT_EQ(z[i], want[i % 7]);
    }
  });
}

TEST(Elementwise, Softmax) {
  each_config([] {
    for (int64_t rows : {1, 2, 37})
      for (int64_t cols : {1, 7, 33, 100, 421}) {
        const int64_t ld = cols + 1;
        auto x = random_floats(size_t(rows * ld), uint32_t(cols), -30.f, 30.f);
        auto ref = ref_softmax(x.data(), ld, rows, cols);
        k::softmax_rows(x.data(), ld, rows, cols);
        EXPECT_LT(rel_err(block(x.data(), ld, rows, cols), ref), 1e-5) << rows << " " << cols;
      }
  });
}

TEST(Elementwise, Softplus) {
  for (float x : {-30.f, -5.f, -1.f, 0.f, 0.5f, 3.f, 19.9f, 20.f, 20.1f, 50.f}) {
    const double ref = x > 20 ? x : std::log1p(std::exp(double(x)));
    EXPECT_NEAR(k::softplus(x), ref, 1e-6 * std::max(1.0, std::fabs(ref))) << x;
  }
}

// ------------------------------------------------------------------ attention
struct AttnCase {
  int64_t B, Nq, Nk, H, dh;
  bool zero_attn, causal, mask, strided;
  float qmag = 2.f;  // q in [-qmag, qmag]: large logits make the kernel raise its softmax
                     // offset in later key blocks (rescaling O and the sums)
};
std::string attn_case_name(const AttnCase& c) {
  return "B " + std::to_string(c.B) + " Nq " + std::to_string(c.Nq) + " Nk " +
         std::to_string(c.Nk) + " H " + std::to_string(c.H) + " dh " + std::to_string(c.dh) +
         " zero " + std::to_string(c.zero_attn) + " causal " + std::to_string(c.causal) + " mask " +
         std::to_string(c.mask) + " qmag " + std::to_string(c.qmag);
}
// A case's descriptor and random q, k, v. Strided: q, k, v are the thirds of one fused
// (Nq = Nk) buffer, or of wider ones, and o rows have 5 columns more than H dh.
struct AttnOperands {
  k::AttnDesc d;
  int64_t hd = 0;  // H dh
  std::vector<float> qb, kb, vb;
  bool strided = false;
  const float* q() const { return qb.data() + (strided ? 1 : 0); }
  const float* kk() const { return kb.data() + (strided ? hd + 1 : 0); }
  const float* v() const { return vb.data() + (strided ? 2 * hd : 0); }
};
AttnOperands attn_operands(const AttnCase& c, bool bf16) {
  AttnOperands a;
  a.hd = c.H * c.dh;
  a.strided = c.strided;
  k::AttnDesc& d = a.d;
  d.B = c.B;
  d.Nq = c.Nq;
  d.Nk = c.Nk;
  d.H = c.H;
  d.dh = c.dh;
  d.zero_attn = c.zero_attn;
  d.causal = c.causal;
  d.bf16 = bf16;
  const int64_t ld = c.strided ? 3 * a.hd + 1 : a.hd;
  d.ldq = d.ldk = d.ldv = ld;
  d.ldo = c.strided ? a.hd + 5 : a.hd;
  a.qb = random_floats(size_t(c.B * c.Nq * ld), 1, -c.qmag, c.qmag);
  a.kb = random_floats(size_t(c.B * c.Nk * ld), 2, -2.f, 2.f);
  a.vb = random_floats(size_t(c.B * c.Nk * ld), 3);
  return a;
}

TEST(Attention, MatchesReference) {
  const AttnCase cases[] = {{1, 1, 1, 1, 8, false, false, false, false},
                            {1, 2, 2, 1, 64, true, false, false, false},
                            {2, 37, 37, 3, 64, true, false, true, true},
                            {1, 37, 130, 2, 8, false, false, false, true},
                            {2, 70, 70, 4, 64, false, true, false, true},
                            {2, 20, 77, 2, 7, true, false, true, false},
                            {1, 77, 77, 2, 33, false, true, true, false},
                            {2, 130, 65, 1, 64, true, true, true, true},
                            {2, 5, 200, 4, 64, false, false, true, false},
                            {2, 37, 300, 2, 64, true, false, true, true, 40.f},
                            {1, 150, 200, 3, 24, false, true, false, false, 60.f}};
  each_config([&] {
    for (const AttnCase& c : cases) {
      SCOPED_TRACE(attn_case_name(c));
      const AttnOperands a = attn_operands(c, false);
      const k::AttnDesc& d = a.d;
      const int64_t hd = a.hd;
      const float *q = a.q(), *kk = a.kk(), *v = a.v();
      std::vector<int32_t> valid;
      for (int64_t b = 0; b < c.B; ++b)
        valid.push_back(int32_t(std::max<int64_t>(1, c.Nk - 3 - 17 * b)));
      if (c.mask && c.B > 1 && c.zero_attn) valid[1] = 0;  // all masked: only the zero key
      const int32_t* kv = c.mask ? valid.data() : nullptr;
      std::vector<float> o(size_t(c.B * c.Nq * d.ldo), 0.f);
      k::attention(d, q, kk, v, o.data(), kv);
      auto ref = ref_attention(d, q, kk, v, kv);
      EXPECT_LT(rel_err(block(o.data(), d.ldo, c.B * c.Nq, hd), ref), 1e-5);
    }
  });
}

// bf16 attention (AVX512-BF16 and AMX) against a double-precision reference of what it is specified
// to compute: q, k, v rounded to bf16 (nearest even), logits t = scale log2(e) q.k, m = max t (and
// 0 with zero_attn), P = bf16(2^(t - m)), o = sum P v / (sum P + zero key 2^-m). The kernel differs
// from it only by float32 arithmetic: its logits are float32 sums of dh exact products (error <=
// (dh + 2) 2^-24 |scale log2(e)| sum |q k|, plus 2^-23 |t| from the scaling), its 2^x is within 1
// ulp, its sums of P and P v are float32 sums of exact products (<= (2 Nk + 8) 2^-24 of the sums of
// magnitudes). Those errors move 2^(t - m) by a relative w (computed per key below); its bf16
// rounding is then the reference's except where p (1 - w) and p (1 + w) round differently — there
// the kernel may take either neighbour, and the tolerance allows that difference (in sum P v and in
// sum P) for that key. Everything else is held to the float32 bound, doubled: a wrong tile, key or
// mask is far outside it (checked by breaking the kernel on purpose).
struct Bf16AttnRef {
  std::vector<float> o;
  std::vector<double> tol;  // per element of o
};
Bf16AttnRef ref_attention_bf16(const k::AttnDesc& d, const float* q, const float* kk,
                               const float* v, const int32_t* kv_valid) {
  const int64_t hd = d.H * d.dh;
  const int64_t ldq = d.ldq ? d.ldq : hd, ldk = d.ldk ? d.ldk : hd, ldv = d.ldv ? d.ldv : hd;
  const double scale = d.scale != 0 ? d.scale : 1.0 / std::sqrt(double(d.dh));
  const double qs = scale / std::log(2.0), u = std::ldexp(1.0, -24);
  Bf16AttnRef r;
  r.o.assign(size_t(d.B * d.Nq * hd), 0.f);
  r.tol.assign(r.o.size(), 0.0);
  for (int64_t b = 0; b < d.B; ++b)
    for (int64_t h = 0; h < d.H; ++h)
      for (int64_t n = 0; n < d.Nq; ++n) {
        std::vector<int64_t> keys;
        for (int64_t m = 0; m < d.Nk; ++m)
          if (!(kv_valid && m >= kv_valid[b]) && !(d.causal && m > n)) keys.push_back(m);
        const size_t nk = keys.size();
        std::vector<double> t(nk), e(nk), p(nk), flip(nk);
        double mx = d.zero_attn ? 0.0 : -INFINITY, emax = 0;
        for (size_t j = 0; j < nk; ++j) {
          double s = 0, sabs = 0;
          for (int64_t c = 0; c < d.dh; ++c) {
            const double x = double(bf16r(q[(b * d.Nq + n) * ldq + h * d.dh + c])) *
                             bf16r(kk[(b * d.Nk + keys[j]) * ldk + h * d.dh + c]);
            s += x;
            sabs += std::fabs(x);
          }
          t[j] = qs * s;
          e[j] = std::fabs(qs) * double(d.dh + 2) * u * sabs + 2 * u * std::fabs(t[j]);
          mx = std::max(mx, t[j]);
          emax = std::max(emax, e[j]);
        }
        double l = 0, fl = 0;
        for (size_t j = 0; j < nk; ++j) {
          const double pe = std::exp2(t[j] - mx);
          p[j] = bf16r(float(pe));
          const double w = 2 * (std::log(2.0) * (e[j] + emax + u * std::fabs(t[j] - mx)) + 2 * u);
          flip[j] = std::fabs(double(bf16r(float(pe * (1 + w)))) - bf16r(float(pe * (1 - w))));
          l += p[j];
          fl += flip[j];
        }
        const double z = d.zero_attn ? std::exp2(-mx) : 0.0;
        l += z;
        if (!(l > 0)) continue;  // no key: o = 0 exactly
        for (int64_t c = 0; c < d.dh; ++c) {
          double acc = 0, aabs = 0, fv = 0;
          for (size_t j = 0; j < nk; ++j) {
            const double vj = bf16r(v[(b * d.Nk + keys[j]) * ldv + h * d.dh + c]);
            acc += p[j] * vj;
            aabs += p[j] * std::fabs(vj);
            fv += flip[j] * std::fabs(vj);
          }
          const double oc = acc / l;
          const size_t idx = size_t((b * d.Nq + n) * hd + h * d.dh + c);
          r.o[idx] = float(oc);
          const double f32 = 2 * ((2.0 * double(nk) + 8) * u * (aabs / l + std::fabs(oc)) +
                                  std::fabs(oc) * z / l * (std::log(2.0) * emax + 4 * u));
          r.tol[idx] = f32 + (fv + std::fabs(oc) * fl) / l + 1e-30;
        }
      }
  return r;
}

// Each bf16 kernel the CPU has: VDPBF16PS (AMX off) and AMX tiles.
TEST(Attention, Bf16KernelsMatchBf16Reference) {
  if (!k::cpu_has_bf16()) {
    GTEST_SKIP() << "no AVX512-BF16 on this CPU: the bf16 flag runs f32";
  }
  // {B, Nq, Nk, H, dh, zero_attn, causal, mask, strided, qmag}; dh 40: not a multiple of 32
  const AttnCase cases[] = {{1, 1, 1, 1, 64, false, false, false, false},
                            {1, 1, 1, 1, 64, true, false, false, false},
                            {2, 37, 37, 3, 64, true, false, true, true},
                            {1, 37, 100, 2, 128, false, false, false, true},
                            {2, 100, 100, 2, 64, false, true, false, false},
                            {2, 100, 37, 1, 128, true, true, true, true},
                            {2, 37, 100, 3, 40, true, false, true, false},
                            {2, 100, 100, 1, 40, false, true, true, true},
                            {2, 100, 1, 2, 64, false, false, false, false},
                            {2, 1, 100, 3, 128, true, false, true, false},
                            {2, 37, 37, 2, 64, false, false, true, false},
                            {2, 100, 100, 2, 64, true, false, false, true, 20.f},
                            {1, 37, 100, 2, 128, false, true, false, false, 40.f},
                            // Nk 70: 96 keys packed, a block of 64 and a last one of 32
                            {2, 70, 70, 2, 64, true, true, true, false},
                            {1, 45, 70, 2, 40, false, false, false, true}};
  const KernelState saved;
  k::set_isa(k::Isa::avx512);
  for (bool amx : {false, true}) {
    if (amx && !k::cpu_has_amx()) continue;
    k::set_amx(amx);
    for (int threads : {1, 2})
      for (const AttnCase& c : cases) {
        omp_set_num_threads(threads);
        SCOPED_TRACE(std::string(amx ? "amx" : "avx512bf16") + " threads " +
                     std::to_string(threads) + " " + attn_case_name(c));
        AttnOperands a = attn_operands(c, true);
        k::AttnDesc& d = a.d;
        const int64_t hd = a.hd;
        const float *q = a.q(), *kk = a.kk(), *v = a.v();
        // item 0: some keys masked; item 1: all masked (o = 0, or the zero key's o = 0)
        std::vector<int32_t> valid(size_t(c.B), 0);
        valid[0] = int32_t(std::max<int64_t>(1, c.Nk - 3));
        const int32_t* kv = c.mask ? valid.data() : nullptr;
        std::vector<float> o(size_t(c.B * c.Nq * d.ldo), 7.f);
        k::attention(d, q, kk, v, o.data(), kv);
        const Bf16AttnRef ref = ref_attention_bf16(d, q, kk, v, kv);
        const std::vector<float> got = block(o.data(), d.ldo, c.B * c.Nq, hd);
        int bad = 0;
        double worst = 0;  // largest |error| / tolerance
        for (size_t i = 0; i < got.size(); ++i) {
          const double err = std::fabs(double(got[i]) - ref.o[i]);
          worst = std::max(worst, err / ref.tol[i]);
          if (!(err <= ref.tol[i]) && bad++ < 3) {
            ADD_FAILURE() << "element " << i << ": " << got[i] << " vs " << ref.o[i] << " (tol "
                          << ref.tol[i] << ")";
          }
        }
        EXPECT_EQ(bad, 0) << "worst error / tolerance " << worst;
        // the columns past each o row are untouched
        if (c.strided) {
          EXPECT_EQ(o[size_t(hd)], 7.f);
        }
        // not the f32 kernel: bf16 rounding is visible (P and v alone differ by ~2^-9)
        if (c.Nk > 1 && !c.mask) {
          d.bf16 = false;
          std::vector<float> of(o.size(), 7.f);
          k::attention(d, q, kk, v, of.data(), kv);
          EXPECT_GT(rel_err(got, block(of.data(), d.ldo, c.B * c.Nq, hd)), 1e-4);
        }
      }
  }
}

// attention_to_bf16 writes bf16(o) of the same kernel, rounded to nearest even, the padding
// columns zeroed; unsupported head sizes (not a multiple of 16) and AMX are refused.
TEST(Attention, Bf16OutputIsTheRoundedAttention) {
  if (!k::cpu_has_bf16()) {
    GTEST_SKIP() << "no AVX512-BF16 on this CPU: no bf16 attention output";
  }
  const AttnCase cases[] = {{1, 1, 1, 1, 16, false, false, false, false},
                            {2, 37, 37, 3, 64, true, false, true, true},
                            {2, 100, 70, 2, 48, false, true, true, false},
                            {1, 45, 100, 2, 32, true, true, false, true},
                            {2, 37, 100, 3, 40, true, false, true, false}};
  const KernelState saved;
  k::set_isa(k::Isa::avx512);
  k::set_amx(false);
  for (int threads : {1, 2})
    for (const AttnCase& c : cases) {
      omp_set_num_threads(threads);
      SCOPED_TRACE("threads " + std::to_string(threads) + " " + attn_case_name(c));
      AttnOperands a = attn_operands(c, true);
      const k::AttnDesc& d = a.d;
      const int64_t hd = a.hd, rows = c.B * c.Nq, ldob = hd + 3, ldo = d.ldo ? d.ldo : hd;
      std::vector<int32_t> valid(size_t(c.B), 0);
      valid[0] = int32_t(std::max<int64_t>(1, c.Nk - 3));
      const int32_t* kv = c.mask ? valid.data() : nullptr;
      std::vector<uint16_t> ob(size_t(rows * ldob), 0xffff);
      ASSERT_EQ(k::attention_bf16_output(d), c.dh % 16 == 0);
      if (c.dh % 16) {
        EXPECT_THROW(k::attention_to_bf16(d, a.q(), a.kk(), a.v(), ob.data(), ldob, kv), Error);
        continue;
      }
      std::vector<float> o(size_t(rows * ldo), 7.f);
      k::attention(d, a.q(), a.kk(), a.v(), o.data(), kv);
      k::attention_to_bf16(d, a.q(), a.kk(), a.v(), ob.data(), ldob, kv);
      for (int64_t r = 0; r < rows; ++r)
        for (int64_t j = 0; j < ldob; ++j) {
          const uint16_t got = ob[size_t(r * ldob + j)];
          if (j < hd)
            ASSERT_TRUE(is_bf16_of(got, o[size_t(r * ldo + j)])) << "row " << r << " col " << j;
          else
            ASSERT_EQ(got, 0) << "row " << r << " padding " << j;
        }
    }
  if (k::cpu_has_amx()) {  // AMX's kernel writes f32 only
    k::set_amx(true);
    AttnOperands a = attn_operands(cases[1], true);
    EXPECT_FALSE(k::attention_bf16_output(a.d));
  }
}

// Without AVX512-BF16 (here: the AVX2 and scalar paths) bf16 attention is the f32 kernel,
// bit for bit.
TEST(Attention, Bf16WithoutAvx512Bf16IsF32) {
  const k::Isa saved = k::isa();
  k::AttnDesc d;
  d.B = 2;
  d.Nq = d.Nk = 37;
  d.H = 2;
  d.dh = 64;
  d.zero_attn = true;
  const size_t n = size_t(d.B * d.Nq * d.H * d.dh);
  auto q = random_floats(n, 1), kk = random_floats(n, 2), v = random_floats(n, 3);
  for (k::Isa is : {k::Isa::scalar, k::Isa::avx2}) {
    if (int(is) > int(k::best_isa())) continue;
    k::set_isa(is);
    std::vector<float> o32(n), o16(n);
    d.bf16 = false;
    k::attention(d, q.data(), kk.data(), v.data(), o32.data(), nullptr);
    d.bf16 = true;
    k::attention(d, q.data(), kk.data(), v.data(), o16.data(), nullptr);
    EXPECT_EQ(o32, o16) << k::isa_name(is);
  }
  k::set_isa(saved);
}

// ------------------------------------------------------------------ conv1d
TEST(Conv1d, MatchesReference) {
  each_config([] {
    for (int64_t Kw : {1, 3})
      for (int64_t dil : {1, 2})
        for (int64_t T : {1, 2, 37})
          for (int variant = 0; variant < 2; ++variant) {
            k::Conv1dDesc d;
            d.B = 2;
            d.max_T = 40;
            d.Cin = 7;
            d.Cout = 33;
            d.Kw = Kw;
            d.dil = dil;
            d.act = variant ? Act::silu : Act::none;
            d.residual = variant == 1;
            auto W = random_floats(size_t(d.Cout * d.Cin * Kw), 1);
            auto bias = random_floats(size_t(d.Cout), 2);
            auto x = random_floats(size_t(d.B * T * d.Cin), 3);
            auto R = random_floats(size_t(d.B * T * d.Cout), 4);
            k::Conv1d conv(d, W.data(), bias.data());
            std::vector<float> scratch(conv.scratch_floats()), y(size_t(d.B * T * d.Cout));
            conv.run(x.data(), y.data(), T, scratch.data(), d.residual ? R.data() : nullptr);
            auto ref =
                ref_conv1d(d, T, x.data(), W.data(), bias.data(), d.residual ? R.data() : nullptr);
            EXPECT_LT(rel_err(y, ref), 1e-5) << Kw << " " << dil << " " << T << " " << variant;
          }
  });
}

// bf16: the im2col is written in bf16 straight into the product's input (AVX512-BF16, AMX),
// or rounded f32 (emulated): either way it equals the f32 convolution of the bf16-rounded x
// and W, to float32 accumulation accuracy.
TEST(Conv1d, Bf16MatchesReferenceOfRoundedInputs) {
  each_config(
      [] {
        for (int64_t Cin : {7, 40})
          for (int64_t dil : {1, 2})
            for (int64_t T : {1, 2, 37}) {
              k::Conv1dDesc d;
              d.B = 2;
              d.max_T = 40;
              d.Cin = Cin;
              d.Cout = 33;
              d.Kw = 3;
              d.dil = dil;
              d.act = Act::silu;
              d.residual = true;
              d.wtype = k::WType::bf16;
              auto W = random_floats(size_t(d.Cout * d.Cin * 3), 5);
              auto bias = random_floats(size_t(d.Cout), 6);
              auto x = random_floats(size_t(d.B * T * d.Cin), 7);
              auto R = random_floats(size_t(d.B * T * d.Cout), 8);
              k::Conv1d conv(d, W.data(), bias.data());
              std::vector<float> scratch(conv.scratch_floats()), y(size_t(d.B * T * d.Cout));
              conv.run(x.data(), y.data(), T, scratch.empty() ? nullptr : scratch.data(), R.data());
              for (float& v : W) v = bf16r(v);
              for (float& v : x) v = bf16r(v);
              auto ref = ref_conv1d(d, T, x.data(), W.data(), bias.data(), R.data());
              EXPECT_LT(rel_err(y, ref), 1e-5) << Cin << " " << dil << " " << T;
            }
      },
      /*amx=*/true);
}

TEST(Kernels, ConvNormsElementwiseMakeNoHeapAllocation) {
  omp_set_num_threads(2);
  const int64_t B = 2, T = 210, C = 512;
  k::Conv1dDesc cd;
  cd.B = B;
  cd.max_T = T;
  cd.Cin = C;
  cd.Cout = C;
  cd.Kw = 3;
  cd.act = Act::silu;
  auto W = random_floats(size_t(C * C * 3), 1), bias = random_floats(size_t(C), 2);
  auto x = random_floats(size_t(B * T * C), 3), ss = random_floats(size_t(B * 2 * C), 4);
  std::vector<float> y(x.size()), z(x.size());
  k::Conv1d conv(cd, W.data(), bias.data());
  std::vector<float> scratch(conv.scratch_floats());
  auto round = [&] {
    conv.run(x.data(), y.data(), T, scratch.data());
    k::layernorm(y.data(), C, z.data(), C, B * T, C, bias.data(), bias.data(), 1e-5f);
    k::adaln(z.data(), C, z.data(), C, B * T, C, T, ss.data(), 2 * C, 1e-6f, true);
    k::groupnorm(z.data(), C, y.data(), C, B * T, C, 8, bias.data(), bias.data(), 1e-5f);
    k::mul_act(y.data(), C, z.data(), C, y.data(), C, B * T, C, Act::gelu);
    k::axpby(0.5f, y.data(), C, 0.5f, z.data(), C, z.data(), C, B * T, C);
    k::add_row(z.data(), C, bias.data(), z.data(), C, B * T, C);
    k::softmax_rows(z.data(), C, B * T, C);
    k::activation(z.data(), C, B * T, C, Act::silu);
  };
  round();
  AllocCounter c;
  for (int i = 0; i < 5; ++i) round();
  EXPECT_EQ(c.count(), 0);
}

// ------------------------------------------------------------------ microkernels, directly
// Every GEMM microkernel of the kernel table (kernels/dispatch.h) of each path this CPU runs,
// called on panels packed here in the layout of kernels/matmul.cpp, against the double
// reference: M odd (6-row tiles, leftover rows, 48-row blocks), N odd (a partial panel and
// partial vectors), K across the f32 kernel's K-chunk boundaries (kKc = 128 in
// kernels/gemm_impl.h), and called on sub-ranges of rows and panels as Matmul's tasks are.
namespace {
namespace kd = tmo::k::detail;
constexpr int64_t kChunk = 128;  // kernels/gemm_impl.h kKc
const int64_t kChunkKs[] = {1,
                            5,
                            kChunk - 1,
                            kChunk,
                            kChunk + 1,
                            2 * kChunk - 1,
                            2 * kChunk,
                            2 * kChunk + 1,
                            3 * kChunk + 7};
struct GemmCase {
  int64_t M, N;
  Act act;
  bool bias, residual;
};
const GemmCase kGemmCases[] = {{1, 1, Act::none, false, false},
                               {13, 77, Act::gelu, true, true},
                               {53, 130, Act::silu, true, false},
                               {20, 130, Act::none, true, true},   // whole panels, no act:
                               {7, 64, Act::none, false, false}};  // the kernels' fast epilogues

// Packs W (N, K) and runs kern over rows [0, 7) and [7, M) of panel 0, then all rows of the
// other panels; X is f32 (ld K + 3) or, for bf16 kernels, rounded to bf16 with Kp columns.
// Returns Y (M, N) and the reference in ref (of the bf16-rounded inputs for bf16 kernels).
std::vector<float> run_gemm_kernel(const kd::GemmKernel& kern, bool bf16, int64_t kq,
                                   const GemmCase& c, int64_t K, std::vector<float>& ref) {
  const int64_t M = c.M, N = c.N, P = (N + kd::kPanel - 1) / kd::kPanel, ldx = K + 3;
  const uint32_t seed = uint32_t(M * 1009 + N * 31 + K);
  auto W = random_floats(size_t(N * K), seed);
  auto X = random_floats(size_t(M * ldx), seed + 1);
  auto R = random_floats(size_t(M * N), seed + 2);
  std::vector<float> bias(size_t(P * kd::kPanel), 0.f);
  if (c.bias) {
    auto b = random_floats(size_t(N), seed + 3);
    std::copy(b.begin(), b.end(), bias.begin());
  }
  const int64_t Kp = (K + kq - 1) / kq * kq;
  std::vector<float> Wf;
  std::vector<uint16_t> Wb, Xb;
  kd::GemmArgs g;
  if (bf16) {
    Wb.assign(size_t(P * Kp * kd::kPanel), 0);
    for (int64_t n = 0; n < N; ++n)
      for (int64_t kk = 0; kk < K; ++kk)
        Wb[size_t(((n / kd::kPanel) * (Kp / 2) + kk / 2) * kd::kPanel * 2 + (n % kd::kPanel) * 2 +
                  kk % 2)] = k::f32_to_bf16(W[size_t(n * K + kk)]);
    Xb.assign(size_t((M + 31) / 32 * 32 * Kp), 0);
    for (int64_t m = 0; m < M; ++m)
      for (int64_t kk = 0; kk < K; ++kk)
        Xb[size_t(m * Kp + kk)] = k::f32_to_bf16(X[size_t(m * ldx + kk)]);
    for (float& v : W) v = bf16r(v);
    for (float& v : X) v = bf16r(v);
    g.Xb = Xb.data();
    g.Wp = Wb.data();
  } else {
    Wf.assign(size_t(P * K * kd::kPanel), 0.f);
    for (int64_t n = 0; n < N; ++n)
      for (int64_t kk = 0; kk < K; ++kk)
        Wf[size_t(((n / kd::kPanel) * K + kk) * kd::kPanel + n % kd::kPanel)] =
            W[size_t(n * K + kk)];
    g.X = X.data();
    g.Wp = Wf.data();
  }
  g.ldx = ldx;
  g.M = M;
  g.K = K;
  g.Kp = Kp;
  g.N = N;
  g.bias = bias.data();
  g.act = c.act;
  g.R = c.residual ? R.data() : nullptr;
  g.ldr = N;
  std::vector<float> Y(size_t(M * N), -7.f);
  g.Y = Y.data();
  g.ldy = N;
  const int64_t split = bf16 && kq == 32 ? std::min<int64_t>(M, 16) : std::min<int64_t>(M, 7);
  kern.run(g, 0, split, 0, 1);
  if (split < M) kern.run(g, split, M, 0, 1);
  if (P > 1) kern.run(g, 0, M, 1, P);
  ref = ref_matmul(X.data(), ldx, W.data(), c.bias ? bias.data() : nullptr, M, K, N, c.act,
                   c.residual ? R.data() : nullptr, N);
  return Y;
}

void check_gemm_kernel(const kd::GemmKernel& kern, bool bf16, int64_t kq) {
  ASSERT_NE(kern.run, nullptr);
  SCOPED_TRACE(kern.name);
  for (const GemmCase& c : kGemmCases)
    for (int64_t K : kChunkKs) {
      SCOPED_TRACE("M " + std::to_string(c.M) + " N " + std::to_string(c.N) + " K " +
                   std::to_string(K));
      std::vector<float> ref;
      auto Y = run_gemm_kernel(kern, bf16, kq, c, K, ref);
      EXPECT_LT(rel_err(Y, ref), 1e-5);
    }
}
}  // namespace

TEST(Microkernels, F32GemmOfEveryPathAtKChunkBoundaries) {
  for (k::Isa is : {k::Isa::scalar, k::Isa::avx2, k::Isa::avx512}) {
    if (int(is) > int(k::best_isa())) {
      GTEST_LOG_(INFO) << "skipped: this CPU cannot run the " << k::isa_name(is) << " path";
      continue;
    }
    const kd::GemmKernel& kern = kd::kernels(is).f32_gemm;
    // the name says what runs: type, op and ISA
    EXPECT_EQ(std::string(kern.name).rfind("f32_gemm_", 0), 0u) << kern.name;
    EXPECT_NE(std::string(kern.name).find(k::isa_name(is)), std::string::npos) << kern.name;
    check_gemm_kernel(kern, false, 1);
    // the K-chunked variant (none on the scalar path): correct, and the same bits, since it
    // sums in the same order
    const kd::GemmKernel& kc = kd::kernels(is).f32_gemm_kc;
    if (is == k::Isa::scalar) {
      EXPECT_EQ(kc.run, nullptr);
      continue;
    }
    EXPECT_NE(std::string(kc.name).find("_kc128_"), std::string::npos) << kc.name;
    check_gemm_kernel(kc, false, 1);
    for (const GemmCase& c : kGemmCases)
      for (int64_t K : kChunkKs) {
        std::vector<float> r1, r2;
        EXPECT_EQ(run_gemm_kernel(kern, false, 1, c, K, r1),
                  run_gemm_kernel(kc, false, 1, c, K, r2))
            << kc.name << " M " << c.M << " N " << c.N << " K " << K;
      }
  }
}

TEST(Microkernels, Bf16GemmAvx512Bf16) {
  if (!k::cpu_has_bf16()) GTEST_SKIP() << "this CPU has no AVX512-BF16";
  const kd::GemmKernel& kern = kd::kernels(k::Isa::avx512).bf16_gemm;
  EXPECT_STREQ(kern.name, "bf16_gemm_6x4v_avx512bf16");
  check_gemm_kernel(kern, true, 2);
}

TEST(Microkernels, Bf16GemmAmx) {
  if (!k::cpu_has_amx()) GTEST_SKIP() << "this CPU has no AMX-BF16 tiles (or Linux refused them)";
  const kd::GemmKernel& kern = kd::kernels(k::Isa::avx512).bf16_gemm_amx;
  EXPECT_STREQ(kern.name, "bf16_gemm_32x32_amx");
  check_gemm_kernel(kern, true, 32);
}

// Matmul reports the microkernel it runs, per path and precision.
TEST(Microkernels, MatmulNamesTheKernelItRuns) {
  const k::Isa saved = k::isa();
  const bool saved_amx = k::amx_enabled();
  const bool saved_kc = k::gemm_k_chunks();
  for (k::Isa is : {k::Isa::scalar, k::Isa::avx2, k::Isa::avx512}) {
    if (int(is) > int(k::best_isa())) continue;
    k::set_isa(is);
    k::set_amx(false);
    auto W = random_floats(8 * 16, 1);
    k::MatmulDesc d = k::matmul_desc(4, 16, 8);
    for (bool chunks : {false, true}) {  // the K blocking chosen when the Matmul is made
      k::set_gemm_k_chunks(chunks);
      k::Matmul f32(d, W.data(), nullptr);
      const kd::GemmKernel& want =
          chunks && is != k::Isa::scalar ? kd::kernels(is).f32_gemm_kc : kd::kernels(is).f32_gemm;
      EXPECT_EQ(std::string(f32.impl_name()), std::string("tmo:") + want.name);
      EXPECT_EQ(std::string(f32.impl_name()).find("bf16"), std::string::npos);
    }
    k::set_gemm_k_chunks(false);  // emulated bf16 runs the f32 kernel: here its whole-K form
    d.wtype = k::WType::bf16;
    k::Matmul b(d, W.data(), nullptr);
    k::set_gemm_k_chunks(saved_kc);
    const std::string bn = b.impl_name();
    EXPECT_NE(bn.find("bf16"), std::string::npos) << bn;
    EXPECT_EQ(bn,
              is == k::Isa::avx512 && k::cpu_has_bf16()
                  ? std::string("tmo:bf16_gemm_6x4v_avx512bf16")
                  : std::string("tmo:") + kd::kernels(is).f32_gemm.name + " (bf16-rounded inputs)");
  }
  k::set_isa(saved);
  k::set_amx(saved_amx || !k::cpu_has_amx());
}
