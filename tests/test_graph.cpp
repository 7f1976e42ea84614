// The graph executor: fused programs give the unfused program's numbers and both give a
// plain eager evaluation's; the memory plan never overlaps two live tensors; run() allocates
// nothing after the first call.
#include <omp.h>

#include <cmath>
#include <random>

#include "graph/graph.h"
#include "kernels/error.h"
#include "kernels/kernels.h"
#include "support/ref_dense.h"
#include "support/support.h"
#include "tools/cli/alloc_count.h"

using namespace tmo;

namespace {

// U(-scale, scale): support's generator (the same draws as before it moved there)
std::vector<float> rnd(size_t n, uint32_t seed, float scale = 1.0f) {
  return tmo::test::random_floats(n, seed, -scale, scale);
}

// Eager references, plain loops in double.
std::vector<float> ref_linear(const std::vector<float>& x, int64_t M, int64_t K,
                              const std::vector<float>& W, int64_t N, const float* b) {
  std::vector<float> y(static_cast<size_t>(M * N));
  for (int64_t m = 0; m < M; ++m)
    for (int64_t n = 0; n < N; ++n) {
      double acc = b ? b[n] : 0.0;
      for (int64_t k = 0; k < K; ++k) acc += double(x[size_t(m * K + k)]) * W[size_t(n * K + k)];
      y[size_t(m * N + n)] = float(acc);
    }
  return y;
}
float gelu(float v) { return float(0.5 * v * (1.0 + std::erf(v / std::sqrt(2.0)))); }
float silu(float v) { return float(v / (1.0 + std::exp(-double(v)))); }

struct MLP {
  int64_t M = 37, K = 33, H = 70, N = 33;
  std::vector<float> x = rnd(size_t(M * K), 1), W1 = rnd(size_t(H * K), 2, 0.2f),
                     b1 = rnd(size_t(H), 3), W2 = rnd(size_t(N * H), 4, 0.2f),
                     b2 = rnd(size_t(N), 5), ss = rnd(size_t(2 * K), 6, 0.5f);
  // y = x + W2 gelu(W1 adaln(x) + b1) + b2, with one item of M rows
  std::shared_ptr<g::Graph> build(g::TId& in, g::TId& out) const {
    auto G = std::make_shared<g::Graph>();
    in = G->input("x", M, K);
    g::TId s = G->constant("ss", ss, 1, 2 * K);
    g::TId h = G->adaln(in, s, M, 1e-6f, false, "adaln");
    h = G->linear(h, W1.data(), H, b1.data(), k::Act::gelu, -1, "fc1");
    out = G->linear(h, W2.data(), N, b2.data(), k::Act::none, in, "fc2");
    G->mark_output(out);
    return G;
  }
  std::vector<float> eager() const {
    std::vector<float> h(static_cast<size_t>(M * K));
    for (int64_t m = 0; m < M; ++m) {
      double mu = 0, var = 0;
      for (int64_t k = 0; k < K; ++k) mu += x[size_t(m * K + k)];
      mu /= K;
      for (int64_t k = 0; k < K; ++k) var += std::pow(x[size_t(m * K + k)] - mu, 2);
      var /= K;
      for (int64_t k = 0; k < K; ++k)
        h[size_t(m * K + k)] =
            float((x[size_t(m * K + k)] - mu) / std::sqrt(var + 1e-6) * (1 + ss[size_t(k)]) +
                  ss[size_t(K + k)]);
    }
    std::vector<float> a = ref_linear(h, M, K, W1, H, b1.data());
    for (auto& v : a) v = gelu(v);
    std::vector<float> y = ref_linear(a, M, H, W2, N, b2.data());
    for (size_t i = 0; i < y.size(); ++i) y[i] += x[i];
    return y;
  }
};

std::vector<float> run_program(const std::shared_ptr<g::Graph>& G, g::TId in, g::TId out,
                               const std::vector<float>& x, bool fuse) {
  g::CompileOptions o;
  o.fuse = fuse;
  g::Program p(G, o);
  EXPECT_EQ(p.check_plan(), "");
  std::copy(x.begin(), x.end(), p.data(in));
  p.run();
  const auto& t = p.tensor(out);
  const float* y = p.data(out);
  return std::vector<float>(y, y + t.rows * t.cols);
}

}  // namespace

TEST(Graph, FusionKeepsNumbers) {
  MLP mlp;
  g::TId in, out;
  auto G = mlp.build(in, out);
  std::vector<float> ref = mlp.eager();
  std::vector<float> fused = run_program(G, in, out, mlp.x, true);
  std::vector<float> plain = run_program(G, in, out, mlp.x, false);
  EXPECT_LT(test::rel_err(plain, ref), 1e-5);
  EXPECT_LT(test::rel_err(fused, ref), 1e-5);
  EXPECT_LT(test::rel_err(fused, plain), 1e-5);
}

TEST(Graph, FusionRemovesNodes) {
  MLP mlp;
  g::TId in, out;
  auto G = mlp.build(in, out);
  g::CompileOptions on, off;
  off.fuse = false;
  g::Program pf(G, on), pu(G, off);
  // unfused: ln, modulate, matmul, bias, gelu, matmul, bias, residual = 8 nodes
  EXPECT_EQ(pu.live_nodes(), 8u);
  // fused: adaln, matmul(bias+gelu), matmul(bias+residual)
  EXPECT_EQ(pf.live_nodes(), 3u);
  EXPECT_NE(pf.dot().find("adaln"), std::string::npos);
}

// Two TIMotion-like blocks: X -> split_sum -> (a', b') -> interleave, with LPA-like readers of
// a' and b' (zero_padded copies, a linear on a view of b'). Fused: split_sum_interleave, the
// readers see strided views of X'; the numbers are the unfused ones bit for bit.
TEST(Graph, SplitSumInterleaveFusion) {
  for (int64_t B : {1, 2})
    for (int64_t T : {1, 5, 37}) {
      const int64_t C = 7, BT = B * T;
      auto G = std::make_shared<g::Graph>();
      std::vector<float> W = rnd(C * C, 3, 0.3f), x = rnd(size_t(2 * BT * 2 * C), 4);
      g::TId in = G->input("X", 2 * BT, 2 * C);
      g::TId h = G->act(in, k::Act::silu, "h");
      g::TId ab = G->split_sum(h, B, T, "split_sum");
      g::TId a = G->view(ab, 0, BT, 0, C), b = G->view(ab, BT, BT, 0, C);
      g::TId X2 = G->interleave(a, b, B, T, "interleave");
      g::TId za = G->zero_padded(a, B, T, g::IntSlot::valid, "za");
      g::TId lb = G->linear(G->view(b, 0, BT, 2, 5), W.data(), C, nullptr, k::Act::none, -1, "lb");
      g::TId s = G->add(X2, G->interleave(za, lb, B, T, "y"), 1, 1, "sum");
      G->mark_output(s);
      std::vector<float> y[2];
      for (int f = 0; f < 2; ++f) {
        g::CompileOptions o;
        o.fuse = f == 1;
        g::Program p(G, o);
        EXPECT_EQ(p.check_plan(), "");
        std::vector<int32_t> valid(size_t(B), int32_t(T > 1 ? T - 1 : T));
        p.set_ints(g::IntSlot::valid, valid.data(), valid.size());
        std::copy(x.begin(), x.end(), p.data(in));
        p.run();
        y[f].assign(p.data(s), p.data(s) + p.tensor(s).rows * p.tensor(s).cols);
        if (f) {
          EXPECT_NE(p.dot().find("split_sum_interleave"), std::string::npos);
        }
      }
      EXPECT_EQ(y[0], y[1]) << "B " << B << " T " << T;
    }
}

// Two persons stacked into one batch (LPA's local branch): zero_padded over [a; b] and then
// over the stacked tensor, AdaLN with scale/shift shared by the stacked batches, fused (the
// second zero_padded then part of the adaln) and not. Checked against the double reference applied
// to each person alone, with valid lengths below T (padded rows must be zero in both halves) and
// different scale/shift per item.
TEST(Graph, StackedBatchesShareScaleShiftAndLengths) {
  for (int64_t B : {1, 3})
    for (int64_t T : {1, 6}) {
      const int64_t C = 9, BT = B * T;
      std::vector<float> xa = rnd(size_t(BT * C), 11), xb = rnd(size_t(BT * C), 12),
                         ss = rnd(size_t(B * 2 * C), 13, 0.5f);
      std::vector<int32_t> valid(static_cast<size_t>(B));
      for (int64_t i = 0; i < B; ++i) valid[size_t(i)] = int32_t(std::max<int64_t>(1, T - i));
      for (bool silu : {false, true})
        for (int f = 0; f < 2; ++f) {
          auto G = std::make_shared<g::Graph>();
          g::TId a = G->input("a", BT, C), b = G->input("b", BT, C);
          g::TId s = G->constant("ss", ss, B, 2 * C);
          g::TId u = G->zero_padded({a, b}, B, T, g::IntSlot::valid, "u");
          g::TId h = G->adaln(u, s, T, 1e-6f, silu, "h", 2);
          g::TId z = G->zero_padded(h, B, T, g::IntSlot::valid, "z", 2);
          G->mark_output(u);
          G->mark_output(z);
          g::CompileOptions o;
          o.fuse = f == 1;
          g::Program p(G, o);
          EXPECT_EQ(p.check_plan(), "");
          // fused: the second zeroing is done by the adaln (in place, after it)
          EXPECT_EQ(p.dot().find("zero_padded\\nz\\n") == std::string::npos, f == 1);
          p.set_ints(g::IntSlot::valid, valid.data(), valid.size());
          std::copy(xa.begin(), xa.end(), p.data(a));
          std::copy(xb.begin(), xb.end(), p.data(b));
          p.run();
          ASSERT_EQ(p.tensor(z).rows, 2 * BT);
          for (int person = 0; person < 2; ++person) {
            std::vector<float> x0 = person ? xb : xa;
            for (int64_t r = 0; r < BT; ++r)
              if (r % T >= valid[size_t(r / T)])
                std::fill(x0.begin() + r * C, x0.begin() + (r + 1) * C, 0.0f);
            std::vector<float> ref =
                tmo::test::ref_adaln(x0.data(), C, BT, C, T, ss.data(), 2 * C, 1e-6, silu);
            for (int64_t r = 0; r < BT; ++r) {
              const bool pad = r % T >= valid[size_t(r / T)];
              const float* ur = p.data(u) + (person * BT + r) * p.tensor(u).ld;
              const float* zr = p.data(z) + (person * BT + r) * p.tensor(z).ld;
              for (int64_t c = 0; c < C; ++c) {
                EXPECT_EQ(ur[c], x0[size_t(r * C + c)]) << person << " " << r;
                const float want = pad ? 0.0f : ref[size_t(r * C + c)];
                EXPECT_NEAR(zr[c], want, 1e-5 * (1 + std::fabs(want)))
                    << "B " << B << " T " << T << " person " << person << " row " << r;
              }
            }
          }
        }
    }
}

// bf16: adalns (one, two stacked batches), products (a matmul, a Kw = 1 conv) and an attention
// write the next products' bf16 input themselves
// (no f32 tensor, no conversion) and the outputs have the bits of converting, with 1 and 2
// threads. A tensor that is also read elsewhere (here: an output) keeps its conversion.
TEST(Graph, Bf16HandoffGivesTheConvertedBits) {
  const int64_t M = 14, C = 33, H = 70;  // two items of 7 rows; M, C, H not multiples of 6, 16
  std::vector<float> x = rnd(size_t(M * C), 31), ss = rnd(size_t(2 * 2 * C), 32, 0.5f),
                     W1 = rnd(size_t(H * C), 33, 0.3f), b1 = rnd(size_t(H), 34),
                     W2 = rnd(size_t(C * H), 35, 0.3f), b2 = rnd(size_t(C), 36),
                     W3 = rnd(size_t(C * C), 37, 0.3f), qkv = rnd(size_t(M * 96), 38),
                     W4 = rnd(size_t(C * 32), 39, 0.3f);
  // LPA's tail: an adaln of two stacked batches (sharing ss) -> a Kw = 1 conv -> a product
  std::vector<float> x2 = rnd(size_t(2 * M * C), 40), Wc = rnd(size_t(C * C), 41, 0.3f),
                     bc = rnd(size_t(C), 42), W5 = rnd(size_t(C * C), 43, 0.3f);
  k::AttnDesc ad;  // 2 heads of 16 over the items' 7 rows
  ad.B = 2;
  ad.H = 2;
  ad.dh = 16;
  const int saved_threads = omp_get_max_threads();
  for (int threads : {1, 2}) {
    omp_set_num_threads(threads);
    std::vector<float> outs[2];
    size_t handoffs[2];
    for (int on = 0; on < 2; ++on) {
      auto G = std::make_shared<g::Graph>();
      g::TId in = G->input("x", M, C);
      g::TId s = G->constant("ss", ss, 2, 2 * C);
      g::TId n = G->adaln(in, s, 7, 1e-6f, false, "norm");
      g::TId h = G->linear(n, W1.data(), H, b1.data(), k::Act::gelu, -1, "fc1");
      g::TId y = G->linear(h, W2.data(), C, b2.data(), k::Act::none, in, "fc2");
      g::TId z = G->linear(y, W3.data(), C, nullptr, k::Act::none, -1, "fc3");
      g::TId qi = G->input("qkv", M, 96);
      g::TId att = G->attention(G->view(qi, 0, M, 0, 32), G->view(qi, 0, M, 32, 32),
                                G->view(qi, 0, M, 64, 32), ad, g::IntSlot::valid, "att");
      g::TId w = G->linear(att, W4.data(), C, nullptr, k::Act::none, -1, "fc4");
      g::TId i2 = G->input("x2", 2 * M, C);
      g::TId n2 = G->adaln(i2, s, 7, 1e-6f, true, "norm2", 2);
      g::TId cv = G->conv1d(n2, 4, 7, Wc.data(), C, 1, 1, bc.data(), k::Act::none, i2, "conv");
      g::TId v5 = G->linear(cv, W5.data(), C, nullptr, k::Act::none, -1, "fc5");
      G->mark_output(y);  // read by fc3 and by the caller: converted
      G->mark_output(z);
      G->mark_output(w);
      G->mark_output(v5);
      g::CompileOptions o;
      o.wtype = k::WType::bf16;
      o.bf16_handoff = on == 1;
      g::Program p(G, o);
      EXPECT_EQ(p.check_plan(), "");
      handoffs[on] = p.bf16_handoffs();
      std::copy(x.begin(), x.end(), p.data(in));
      std::copy(qkv.begin(), qkv.end(), p.data(qi));
      std::copy(x2.begin(), x2.end(), p.data(i2));
      const int32_t valid[2] = {7, 4};
      p.set_ints(g::IntSlot::valid, valid, 2);
      p.run();
      outs[on].assign(p.data(y), p.data(y) + M * C);
      outs[on].insert(outs[on].end(), p.data(z), p.data(z) + M * C);
      outs[on].insert(outs[on].end(), p.data(w), p.data(w) + M * C);
      outs[on].insert(outs[on].end(), p.data(v5), p.data(v5) + 2 * M * C);
    }
    EXPECT_EQ(handoffs[0], 0u);
    // fc1 and conv from the adalns, fc2 from fc1, fc5 from conv, fc4 from the attention, where
    // the CPU's kernels do
    k::Matmul probe(k::matmul_desc(M, C, H, k::WType::bf16), W1.data(), nullptr);
    k::AttnDesc bd = ad;
    bd.bf16 = true;
    const bool takes = probe.bf16_input(nullptr) != nullptr;
    const size_t want = (takes && k::adaln_bf16_supported(C) ? 2u : 0u) +
                        (probe.bf16_output() ? 2u : 0u) +
                        (takes && k::attention_bf16_output(bd) ? 1u : 0u);
    EXPECT_EQ(handoffs[1], want);
    ASSERT_EQ(outs[0].size(), outs[1].size());
    for (size_t i = 0; i < outs[0].size(); ++i)
      ASSERT_EQ(outs[0][i], outs[1][i]) << "element " << i << " threads " << threads;
  }
  omp_set_num_threads(saved_threads);
}

// split_sum's a' read before the interleave (or directly) keeps the two ops.
TEST(Graph, SplitSumInterleaveNotFusedWhenReadEarlier) {
  const int64_t B = 2, T = 3, C = 4, BT = B * T;
  auto G = std::make_shared<g::Graph>();
  g::TId in = G->input("X", 2 * BT, 2 * C);
  g::TId ab = G->split_sum(in, B, T, "split_sum");
  g::TId a = G->view(ab, 0, BT, 0, C), b = G->view(ab, BT, BT, 0, C);
  g::TId early = G->act(a, k::Act::silu, "early");
  g::TId X2 = G->interleave(a, b, B, T, "interleave");
  G->mark_output(early);
  G->mark_output(X2);
  g::Program p(G, {});
  EXPECT_EQ(p.dot().find("split_sum_interleave"), std::string::npos);
  std::vector<float> x = rnd(size_t(2 * BT * 2 * C), 5), a_ref(size_t(BT * C)), b_ref(a_ref.size());
  std::copy(x.begin(), x.end(), p.data(in));
  p.run();
  k::split_sum(x.data(), a_ref.data(), C, b_ref.data(), C, B, T, C);
  for (size_t i = 0; i < a_ref.size(); ++i)
    EXPECT_NEAR(p.data(early)[i], silu(a_ref[i]), 1e-6 * (1 + std::fabs(a_ref[i])));
}

// A residual produced after the matmul must not be folded into it.
TEST(Graph, ResidualFromLaterNodeIsNotFused) {
  auto G = std::make_shared<g::Graph>();
  std::vector<float> W = rnd(16 * 16, 9, 0.3f), x = rnd(5 * 16, 10);
  g::TId in = G->input("x", 5, 16);
  g::TId y = G->linear(in, W.data(), 16, nullptr, k::Act::none, -1, "mm");
  g::TId later = G->act(in, k::Act::silu, "later");
  g::TId out = G->add(y, later, 1, 1, "sum");
  G->mark_output(out);
  std::vector<float> a = run_program(G, in, out, x, true), b = run_program(G, in, out, x, false);
  EXPECT_LT(test::rel_err(a, b), 1e-6);
  std::vector<float> ref = ref_linear(x, 5, 16, W, 16, nullptr);
  for (size_t i = 0; i < ref.size(); ++i) ref[i] += silu(x[i]);
  EXPECT_LT(test::rel_err(a, ref), 1e-5);
}

// Random chains of ops of random widths: the plan is sound and reuses memory; fused equals
// unfused.
TEST(Graph, RandomGraphsPlanAndFuse) {
  std::mt19937 rng(42);
  for (int trial = 0; trial < 20; ++trial) {
    auto G = std::make_shared<g::Graph>();
    int64_t rows = 1 + int64_t(rng() % 40), cols = 1 + int64_t(rng() % 50);
    g::TId in = G->input("x", rows, cols);
    g::TId cur = in;
    std::vector<g::TId> live{in};
    std::vector<std::vector<float>> keep;
    int n = 3 + int(rng() % 10);
    for (int i = 0; i < n; ++i) {
      int64_t c = G->t(cur).cols;
      switch (rng() % 5) {
        case 0: {
          int64_t N = 1 + int64_t(rng() % 60);
          keep.push_back(rnd(size_t(N * c), uint32_t(rng()), 0.3f));
          keep.push_back(rnd(size_t(N), uint32_t(rng())));
          g::TId res = -1;
          if (N == c && rng() % 2) res = live[rng() % live.size()];
          if (res >= 0 && G->t(res).cols != N) res = -1;
          cur = G->linear(cur, keep[keep.size() - 2].data(), N, keep.back().data(),
                          rng() % 2 ? k::Act::gelu : k::Act::none, res);
          break;
        }
        case 1:
          cur = G->act(cur, k::Act::silu);
          break;
        case 2:
          cur = G->layernorm(cur, nullptr, nullptr, 1e-5f);
          break;
        case 3: {
          g::TId other = live[rng() % live.size()];
          if (G->t(other).cols == c) cur = G->add(cur, other, 0.5f, 2.0f);
          break;
        }
        default:
          cur = G->copy(cur);
          break;
      }
      live.push_back(cur);
    }
    G->mark_output(cur);
    std::vector<float> x = rnd(size_t(rows * cols), uint32_t(trial));
    g::CompileOptions o;
    g::Program p(G, o);
    ASSERT_EQ(p.check_plan(), "") << "trial " << trial;  // exact arena figures: below
    std::vector<float> a = run_program(G, in, cur, x, true), b = run_program(G, in, cur, x, false);
    EXPECT_LT(test::rel_err(a, b), 1e-5) << "trial " << trial;
  }
}

TEST(Graph, PlannerReusesMemory) {
  // A long chain: each intermediate dies after the next node, so the arena holds ~3 buffers.
  auto G = std::make_shared<g::Graph>();
  g::TId x = G->input("x", 64, 64);
  g::TId cur = x;
  for (int i = 0; i < 20; ++i) cur = G->act(cur, k::Act::silu);
  G->mark_output(cur);
  g::Program p(G, {});
  EXPECT_EQ(p.check_plan(), "");
  // at node i the input, t_{i-1} and t_i are live: 3 buffers, the least any valid plan holds
  EXPECT_EQ(p.arena_bytes(), 3 * 64 * 64 * sizeof(float));
  EXPECT_EQ(p.naive_bytes(), 21 * 64 * 64 * sizeof(float));
}

// Tensors of different sizes, worked by hand (floats; a tensor is live from the node writing
// it to the last node reading it, the input and the output to the end):
//   x (16x64) 1024 live always; a = x W1 (16x256) 4096 [0,1]; b = copy(a) 4096 [1,2];
//   c = b W2 (16x64) 1024 [2,3]; d = copy(c) 1024 [3,end].
// Peak of the live sums: x + a + b = 9216 at node 1, so no valid plan is smaller; the naive sum
// is 11264. Largest first reaches the peak: a at 0, b at 4096, x at 8192, c at 0, d at 1024.
TEST(Graph, PlannerPacksToThePeak) {
  auto G = std::make_shared<g::Graph>();
  std::vector<float> W1 = rnd(64 * 256, 1, 0.1f), W2 = rnd(256 * 64, 2, 0.1f);
  g::TId x = G->input("x", 16, 64);
  g::TId a = G->linear(x, W1.data(), 256, nullptr);
  g::TId c = G->linear(G->copy(a), W2.data(), 64, nullptr);
  G->mark_output(G->copy(c));
  g::Program p(G, {});
  EXPECT_EQ(p.check_plan(), "");
  EXPECT_EQ(p.arena_bytes(), 9216 * sizeof(float));
  EXPECT_EQ(p.naive_bytes(), 11264 * sizeof(float));
}

TEST(Graph, RunDoesNotAllocate) {
  if (!alloc::hooks_active()) GTEST_SKIP() << "allocation hooks are off under the sanitizers";
  MLP mlp;
  g::TId in, out;
  auto G = mlp.build(in, out);
  g::Program p(G, {});
  std::copy(mlp.x.begin(), mlp.x.end(), p.data(in));
  p.run();  // warm-up (oneDNN may set up on first execution)
  alloc::reset();
  alloc::enable(true);
  for (int i = 0; i < 10; ++i) p.run();
  alloc::enable(false);
  EXPECT_EQ(alloc::count(), 0u);
}

// ---------------------------------------------------------------- frame count (Dim)
namespace {

// A random chain of sequence ops on B items of T frames (C = 64 channels), built with T
// symbolic (Dim::T(), compiled for a maximum) or a plain number (compiled for exactly T).
// The choices depend on `seed` only, so both builds are the same graph.
struct SeqGraph {
  static constexpr int64_t B = 2, C = 64, S = 16;
  std::shared_ptr<g::Graph> G;
  g::TId in = -1;
  std::vector<g::TId> outs;
  std::vector<std::vector<float>> keep;

  const float* w(size_t n, std::mt19937& rng, float scale, float lo = 0) {
    std::vector<float> v = rnd(n, uint32_t(rng()), scale);
    for (float& x : v) x += lo;
    keep.push_back(std::move(v));
    return keep.back().data();
  }

  SeqGraph(uint32_t seed, g::Dim T, int64_t max_frames) {
    G = max_frames ? std::make_shared<g::Graph>(max_frames) : std::make_shared<g::Graph>();
    std::mt19937 rng(seed);
    const g::Dim BT = B * T;
    in = G->input("x", BT, C);
    g::TId cur = in;
    std::vector<g::TId> live{in};
    // (several draws in one call's arguments happen in an unspecified but, for this binary,
    // fixed order: both builds draw the same numbers)
    auto lin = [&](g::TId x, int64_t N, k::Act a, g::TId res = -1) {
      const float* W = w(size_t(N * G->t(x).cols), rng, 0.15f);
      return G->linear(x, W, N, w(size_t(N), rng, 0.1f), a, res);
    };
    const int n = 4 + int(rng() % 6);
    for (int i = 0; i < n; ++i) {
      switch (rng() % 11) {
        case 0:
          cur = lin(cur, C, rng() % 2 ? k::Act::gelu : k::Act::none,
                    rng() % 2 ? live[rng() % live.size()] : -1);
          break;
        case 1: {
          g::TId ss = G->constant("ss", rnd(size_t(B * 2 * C), uint32_t(rng()), 0.5f), B, 2 * C);
          cur = G->adaln(cur, ss, T, 1e-6f, rng() % 2 == 0);
          break;
        }
        case 2: {  // attention over a fused QKV, key padding from the valid lengths
          g::TId qkv = lin(cur, 3 * C, k::Act::none);
          k::AttnDesc d;
          d.B = B;
          d.H = 4;
          d.dh = C / 4;
          d.zero_attn = rng() % 2 == 0;
          cur = G->attention(G->view(qkv, 0, BT, 0, C), G->view(qkv, 0, BT, C, C),
                             G->view(qkv, 0, BT, 2 * C, C), d, g::IntSlot::valid);
          break;
        }
        case 3: {  // interleave with an earlier tensor, mix at 2T, split-sum back
          g::TId X = G->interleave(cur, live[rng() % live.size()], B, T);
          if (rng() % 2)
            X = G->token_shift(X, B, 2 * T, 64, 1);
          else
            X = lin(X, 2 * C, k::Act::silu);
          g::TId ab = G->split_sum(X, B, T);
          g::TId a = G->view(ab, 0, BT, 0, C), b = G->view(ab, BT, BT, 0, C);
          cur = rng() % 3 == 0 ? G->add(a, b, 1, -0.5f) : G->copy(rng() % 2 ? a : b);
          break;
        }
        case 4:
          cur = G->zero_padded(cur, B, T, g::IntSlot::valid);
          break;
        case 5: {
          const int64_t kw = rng() % 2 ? 3 : 1;
          cur = G->conv1d(cur, B, T, w(size_t(C * C * kw), rng, 0.1f), C, kw, 1,
                          w(size_t(C), rng, 0.1f), k::Act::none, rng() % 2 ? cur : -1);
          break;
        }
        case 6:
          cur = G->dwconv(cur, B, T, w(size_t(C * 4), rng, 0.4f), 4, w(size_t(C), rng, 0.1f),
                          rng() % 2 == 0, rng() % 2 == 0);
          break;
        case 7: {
          g::TId r = lin(cur, C, k::Act::none), kk = lin(cur, C, k::Act::none);
          g::TId v = lin(cur, C, k::Act::none), dec = lin(cur, C, k::Act::none);
          cur = G->wkv6(r, kk, v, dec, w(size_t(C), rng, 0.5f), B, T, 64, rng() % 2 == 0);
          break;
        }
        case 8: {
          g::TId delta = lin(cur, C, k::Act::none), dbc = lin(cur, 2 * S, k::Act::none);
          cur = G->scan(cur, delta, G->view(dbc, 0, BT, 0, S), G->view(dbc, 0, BT, S, S),
                        live[rng() % live.size()], w(size_t(C), rng, 0.5f),
                        w(size_t(C * S), rng, 0.4f, -0.6f), w(size_t(C), rng, 1.0f), B, T,
                        rng() % 2 == 0);
          break;
        }
        case 9: {  // the frames of item 1: a view starting at row T
          g::TId one = G->copy(G->view(cur, T, T, 0, C), "item1");
          G->mark_output(one);
          outs.push_back(one);
          break;
        }
        default:
          cur = G->layernorm(cur, nullptr, nullptr, 1e-5f);
          break;
      }
      live.push_back(cur);
    }
    g::TId last = G->pick_rows(cur, B, T, "last_valid");
    G->mark_output(cur);
    G->mark_output(last);
    outs.push_back(cur);
    outs.push_back(last);
  }
};

// Runs at Tp frames: input rows b*Tp + t, valid lengths Tp - b (at least 1), picks each
// item's last valid frame. Returns every output, concatenated.
std::vector<float> run_seq(g::Program& p, const SeqGraph& sg, const std::vector<float>& x,
                           int64_t Tp) {
  std::copy(x.begin(), x.begin() + Tp * SeqGraph::B * SeqGraph::C, p.data(sg.in));
  std::vector<int32_t> valid(SeqGraph::B), pick(SeqGraph::B);
  for (int64_t b = 0; b < SeqGraph::B; ++b) {
    valid[size_t(b)] = int32_t(std::max<int64_t>(1, Tp - b));
    pick[size_t(b)] = valid[size_t(b)] - 1;
  }
  p.set_ints(g::IntSlot::valid, valid.data(), valid.size());
  p.set_ints(g::IntSlot::pick, pick.data(), pick.size());
  p.run();
  std::vector<float> all;
  for (g::TId o : sg.outs) {
    const g::Tensor& t = p.tensor(o);
    const float* y = p.data(o);
    for (int64_t r = 0; r < t.rows; ++r) all.insert(all.end(), y + r * t.ld, y + r * t.ld + t.cols);
  }
  return all;
}

}  // namespace

// A random graph compiled once for T_max runs at shorter T' and gives what the same graph
// built and compiled for exactly T' gives; the T_max plan stays sound at every T'.
TEST(Graph, RandomSequenceGraphsRunAtShorterFrames) {
  const int64_t Tmax = 13;
  for (uint32_t trial = 0; trial < 24; ++trial) {
    SeqGraph big(1000 + trial, g::Dim::T(), Tmax);
    g::Program p(big.G, {});
    // x for T' is the first T' rows of x_max's items; written compact (item b at row b*T')
    std::vector<float> xmax = rnd(size_t(SeqGraph::B * Tmax * SeqGraph::C), trial + 7);
    for (int64_t Tp : {Tmax, int64_t(1), int64_t(7), int64_t(2), Tmax - 1}) {
      std::vector<float> x(size_t(SeqGraph::B * Tp * SeqGraph::C));
      for (int64_t b = 0; b < SeqGraph::B; ++b)
        std::copy(xmax.begin() + b * Tmax * SeqGraph::C,
                  xmax.begin() + (b * Tmax + Tp) * SeqGraph::C, x.begin() + b * Tp * SeqGraph::C);
      p.set_frames(Tp);
      ASSERT_EQ(p.frames(), Tp);
      ASSERT_EQ(p.check_plan(), "") << "trial " << trial << ", T' = " << Tp;
      std::vector<float> got = run_seq(p, big, x, Tp);
      SeqGraph exact(1000 + trial, g::Dim(Tp), 0);
      g::Program q(exact.G, {});
      std::vector<float> want = run_seq(q, exact, x, Tp);
      ASSERT_EQ(got.size(), want.size()) << "trial " << trial << ", T' = " << Tp;
      EXPECT_LE(test::rel_err(got, want), 1e-6) << "trial " << trial << ", T' = " << Tp;
      // at T' = T_max the program is the one compiled directly: the same bytes
      if (Tp == Tmax) {
        EXPECT_EQ(got, want) << "trial " << trial;
      }
    }
  }
}

TEST(Graph, FramesAreCheckedAndAffine) {
  const g::Dim T = g::Dim::T();
  EXPECT_EQ((2 * (3 * T + 1) - T).str(), "5T+2");
  EXPECT_EQ((2 * T + 1).at(10), 21);
  auto G = std::make_shared<g::Graph>(8);
  g::TId x = G->input("x", 2 * T, 16);
  EXPECT_EQ(G->t(x).rows, 16);
  EXPECT_THROW(G->view(x, T + 1, T, 0, 16), Error);  // past the end at every T
  EXPECT_THROW(G->input("shrinks", 20 - T, 4), Error);
  EXPECT_THROW(G->input("empty at T = 1", T - 1, 4), Error);
  EXPECT_THROW(g::Graph().input("no max", T, 4), Error);
  g::TId y = G->act(G->view(x, T, T, 0, 16), k::Act::silu);
  G->mark_output(y);
  g::Program p(G, {});
  EXPECT_EQ(p.frames(), 8);
  EXPECT_THROW(p.set_frames(0), Error);
  EXPECT_THROW(p.set_frames(9), Error);
  EXPECT_NE(p.check_plan(9), "");
  p.set_frames(3);
  EXPECT_EQ(p.tensor(y).rows, 3);
  for (int i = 0; i < 6; ++i) p.data(x)[i * 16] = float(i);
  p.run();
  EXPECT_FLOAT_EQ(p.data(y)[0], silu(3.0f));  // row T' of x is item 1's first row
  EXPECT_FLOAT_EQ(p.data(y)[2 * 16], silu(5.0f));
  g::Program none(std::make_shared<g::Graph>(), {});
  EXPECT_THROW(none.set_frames(1), Error);
}

TEST(Graph, SetFramesAndRunDoNotAllocate) {
  if (!alloc::hooks_active()) GTEST_SKIP() << "allocation hooks are off under the sanitizers";
  SeqGraph sg(1003, g::Dim::T(), 13);
  g::Program p(sg.G, {});
  std::vector<float> x = rnd(size_t(SeqGraph::B * 13 * SeqGraph::C), 5);
  run_seq(p, sg, x, 13);                         // warm-up
  std::vector<int32_t> valid{1, 1}, pick{0, 0};  // within every T' below
  alloc::reset();
  alloc::enable(true);
  for (int64_t Tp : {5, 13, 1, 3}) {
    p.set_frames(Tp);
    p.set_ints(g::IntSlot::valid, valid.data(), valid.size());
    p.set_ints(g::IntSlot::pick, pick.data(), pick.size());
    p.run();
  }
  alloc::enable(false);
  EXPECT_EQ(alloc::count(), 0u);
}
