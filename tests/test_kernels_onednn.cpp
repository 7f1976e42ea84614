// oneDNN's matmul primitive and the native Matmul agree on every epilogue and odd shape, so
// the microbenchmark's side-by-side rates compare the same computation.
#include <omp.h>

#include "kernels/kernels.h"
#include "support/ref_dense.h"
#include "support/support.h"

using namespace tmo;

TEST(OnednnMatmul, MatchesReferenceAndNative) {
  const k::Act acts[] = {k::Act::none, k::Act::gelu,    k::Act::silu,    k::Act::quick_gelu,
                         k::Act::relu, k::Act::relu_sq, k::Act::sigmoid, k::Act::tanh};
  struct Shape {
    int64_t M, K, N;
  } shapes[] = {{1, 7, 33}, {37, 100, 17}, {2, 64, 64}, {45, 33, 130}};
  for (int threads : {1, 2}) {
    omp_set_num_threads(threads);
    for (auto s : shapes)
      for (k::Act a : acts)
        for (bool res : {false, true}) {
          auto W = test::random_floats(size_t(s.N * s.K), 1),
               X = test::random_floats(size_t(s.M * s.K), 2),
               b = test::random_floats(size_t(s.N), 3),
               R = test::random_floats(size_t(s.M * s.N), 4);
          k::MatmulDesc d = k::matmul_desc(s.M, s.K, s.N);
          d.bias = true;
          d.act = a;
          d.residual = res;
          k::OnednnMatmul dm(d, W.data(), b.data());
          k::Matmul nm(d, W.data(), b.data());
          std::vector<float> y1(size_t(s.M * s.N)), y2(y1.size());
          dm.run(X.data(), y1.data(), s.M, R.data());
          nm.run(X.data(), y2.data(), s.M, R.data());
          auto ref = test::ref_matmul(X.data(), s.K, W.data(), b.data(), s.M, s.K, s.N, a,
                                      res ? R.data() : nullptr, s.N);
          EXPECT_LT(test::rel_err(y1, ref), 2e-5)
              << s.M << "x" << s.K << "x" << s.N << " act " << int(a) << " res " << res;
          EXPECT_LT(test::rel_err(y1, y2), 2e-5);
        }
  }
}

TEST(OnednnMatmul, StridedAndBf16) {
  const int64_t M = 20, K = 48, N = 24, ldx = 64, ldy = 40;
  auto W = test::random_floats(size_t(N * K), 5), X = test::random_floats(size_t(M * ldx), 6);
  for (k::WType wt : {k::WType::f32, k::WType::bf16}) {
    k::MatmulDesc d = k::matmul_desc(M, K, N, wt);
    d.ldx = ldx;
    d.ldy = ldy;
    k::OnednnMatmul dm(d, W.data(), nullptr);
    k::Matmul nm(d, W.data(), nullptr);
    std::vector<float> y1(size_t(M * ldy), 7.f), y2(y1.size(), 7.f);
    dm.run(X.data(), y1.data(), M);
    nm.run(X.data(), y2.data(), M);
    EXPECT_LT(test::rel_err(y1, y2), wt == k::WType::f32 ? 2e-5 : 2e-3);
    for (int64_t r = 0; r < M; ++r)
      for (int64_t c = N; c < ldy; ++c) EXPECT_EQ(y1[size_t(r * ldy + c)], 7.f);  // untouched
  }
}
