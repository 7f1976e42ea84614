// The graph executor: fused programs give the unfused program's numbers and both give a
// plain eager evaluation's; the memory plan never overlaps two live tensors; run() allocates
// nothing after the first call.
#include <cmath>
#include <random>

#include "graph/graph.h"
#include "support/support.h"
#include "tools/cli/alloc_count.h"

using namespace tmo;

namespace {

std::vector<float> rnd(size_t n, uint32_t seed, float scale = 1.0f) {
  std::mt19937 g(seed);
  std::uniform_real_distribution<float> u(-scale, scale);
  std::vector<float> v(n);
  for (auto& x : v) x = u(g);
  return v;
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
    ASSERT_EQ(p.check_plan(), "") << "trial " << trial;
    EXPECT_LE(p.arena_bytes(), p.naive_bytes());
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
  EXPECT_LE(p.arena_bytes(), 3 * 64 * 64 * sizeof(float));
  EXPECT_GE(p.naive_bytes(), 21 * 64 * 64 * sizeof(float));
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
