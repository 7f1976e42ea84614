// The sequence kernels (interleave, split_sum, zero_padded, dwconv_causal, token_shift, wkv6,
// selective_scan) against the double references of tests/support/ref_seq.h, on random data and
// odd shapes, with 1 and 2 threads and every ISA path the CPU has.
#include <omp.h>

#include <cmath>
#include <cstring>
#include <functional>
#include <random>
#include <string>
#include <vector>

#include "kernels/error.h"
#include "kernels/kernels.h"
#include "kernels/seq_math.h"  // the private vector exp, tested on its own at the end
#include "support/each_config.h"
#include "support/ref_dense.h"
#include "support/ref_seq.h"
#include "support/support.h"

using namespace tmo;
using tmo::test::rel_err;

namespace {

// support's generator (support/ref_dense.h), a new seed per call
std::vector<float> rand_vec(size_t n, float lo = -1.f, float hi = 1.f) {
  static uint32_t seed = 1234;
  return tmo::test::random_floats(n, seed++, lo, hi);
}

// Once per (ISA path the CPU has) x (1, 2 threads): support/each_config.h.
void for_each_config(const std::function<void()>& f) { tmo::test::each_config(f); }

// Compares rows x cols matrices with leading dim ld: max |got - want| / max |want| over the
// matrix, and the padding columns (cols..ld) must be exactly what they were (untouched).
void expect_close(const std::vector<float>& got, const std::vector<float>& want, int64_t rows,
                  int64_t cols, int64_t ld, double tol, const std::string& what) {
  ASSERT_EQ(got.size(), want.size()) << what;
  std::vector<float> g, w;
  for (int64_t r = 0; r < rows; ++r)
    for (int64_t c = 0; c < ld; ++c) {
      const size_t i = size_t(r * ld + c);
      if (i >= got.size()) break;
      if (c < cols) {
        g.push_back(got[i]), w.push_back(want[i]);
      } else {
        ASSERT_EQ(std::memcmp(&got[i], &want[i], 4), 0)
            << what << ": padding column " << c << " of row " << r << " was written";
      }
    }
  const double e = rel_err(g, w);
  EXPECT_LE(e, tol) << what;
}

}  // namespace

// ------------------------------------------------------------------ interleave / split_sum

TEST(KernelsSeq, InterleaveAndSplitSum) {
  for (int64_t B : {1, 2})
    for (int64_t T : {1, 2, 37, 50})
      for (int64_t C : {1, 7, 33, 100}) {
        const int64_t lda = C + 3, ldb = C + 5;
        const auto a = rand_vec(size_t(B * T * lda)), b = rand_vec(size_t(B * T * ldb));
        std::vector<float> want_X(size_t(B * 2 * T * 2 * C));
        test::ref_interleave(a.data(), lda, b.data(), ldb, want_X.data(), B, T, C);
        // split_sum of an arbitrary X (not one interleave made: that would be a + b twice over)
        const auto X = rand_vec(want_X.size());
        const auto init_a = rand_vec(a.size()), init_b = rand_vec(b.size());
        auto want_a = init_a, want_b = init_b;
        test::ref_split_sum(X.data(), want_a.data(), lda, want_b.data(), ldb, B, T, C);
        const std::string what =
            "B " + std::to_string(B) + " T " + std::to_string(T) + " C " + std::to_string(C);
        for_each_config([&] {
          std::vector<float> got_X(want_X.size(), NAN);
          k::interleave(a.data(), lda, b.data(), ldb, got_X.data(), B, T, C);
          EXPECT_EQ(std::memcmp(got_X.data(), want_X.data(), want_X.size() * 4), 0) << what;
          auto got_a = init_a, got_b = init_b;
          k::split_sum(X.data(), got_a.data(), lda, got_b.data(), ldb, B, T, C);
          // one float addition each: exactly the double sum rounded once
          expect_close(got_a, want_a, B * T, C, lda, 0.0, "split_sum a, " + what);
          expect_close(got_b, want_b, B * T, C, ldb, 0.0, "split_sum b, " + what);
        });
      }
}

// The fused form equals split_sum then interleave, bit for bit (the same additions).
TEST(KernelsSeq, SplitSumInterleave) {
  for (int64_t B : {1, 2})
    for (int64_t T : {1, 2, 37})
      for (int64_t C : {1, 7, 33, 100}) {
        const auto X = rand_vec(size_t(B * 2 * T * 2 * C));
        std::vector<float> a(size_t(B * T * C)), b(a.size()), want(X.size());
        test::ref_split_sum(X.data(), a.data(), C, b.data(), C, B, T, C);
        test::ref_interleave(a.data(), C, b.data(), C, want.data(), B, T, C);
        const std::string what =
            "B " + std::to_string(B) + " T " + std::to_string(T) + " C " + std::to_string(C);
        for_each_config([&] {
          std::vector<float> got(X.size(), NAN);
          k::split_sum_interleave(X.data(), got.data(), B, T, C);
          EXPECT_EQ(std::memcmp(got.data(), want.data(), want.size() * 4), 0) << what;
        });
      }
  std::vector<float> X(16);
  EXPECT_THROW(k::split_sum_interleave(X.data(), X.data(), 1, 2, 2), Error);
}

TEST(KernelsSeq, ZeroPadded) {
  const int64_t B = 3, T = 37, C = 33, ld = 40;
  const int32_t valid[B] = {0, 5, 40};
  const auto x0 = rand_vec(size_t(B * T * ld));
  const int64_t ldy = 35;  // out of place: another leading dimension
  const auto y0 = rand_vec(size_t(B * T * ldy));
  for_each_config([&] {
    auto x = x0;
    k::zero_padded(x.data(), ld, x.data(), ld, B, T, C, valid);  // in place
    auto y = y0;
    k::zero_padded(x0.data(), ld, y.data(), ldy, B, T, C, valid);
    for (int64_t b = 0; b < B; ++b)
      for (int64_t t = 0; t < T; ++t) {
        for (int64_t c = 0; c < ld; ++c) {
          const size_t i = size_t((b * T + t) * ld + c);
          const float want = (t >= valid[b] && c < C) ? 0.f : x0[i];
          ASSERT_EQ(x[i], want) << "in place: b " << b << " t " << t << " c " << c;
        }
        for (int64_t c = 0; c < ldy; ++c) {  // columns C.. of y untouched
          const size_t i = size_t((b * T + t) * ldy + c);
          const float want = c >= C          ? y0[i]
                             : t >= valid[b] ? 0.f
                                             : x0[size_t((b * T + t) * ld + c)];
          ASSERT_EQ(y[i], want) << "copy: b " << b << " t " << t << " c " << c;
        }
      }
    auto z = x0;
    k::zero_padded(z.data(), ld, z.data(), ld, B, T, C, nullptr);  // no lengths, in place: no-op
    EXPECT_EQ(z, x0);
    auto w = y0;
    k::zero_padded(x0.data(), ld, w.data(), ldy, B, T, C, nullptr);  // no lengths: a copy
    for (int64_t r = 0; r < B * T; ++r)
      for (int64_t c = 0; c < ldy; ++c)
        ASSERT_EQ(w[size_t(r * ldy + c)], c < C ? x0[size_t(r * ld + c)] : y0[size_t(r * ldy + c)]);
  });
  std::vector<float> s(8);
  EXPECT_THROW(k::zero_padded(s.data(), 4, s.data(), 2, 1, 2, 2, nullptr), Error);
}

// ------------------------------------------------------------------ token shift

TEST(KernelsSeq, TokenShift) {
  struct Case {
    int64_t D, hs, d;
  };
  for (int64_t N : {1, 2, 37, 50})
    for (Case cs : {Case{128, 64, 1}, Case{192, 64, 2}, Case{14, 2, 1}, Case{24, 8, 0},
                    Case{64, 64, 60}, Case{12, 6, -1}}) {
      const int64_t B = 2, ldx = cs.D + 4, ldy = cs.D + 3;
      const auto x = rand_vec(size_t(B * N * ldx));
      const auto y0 = rand_vec(size_t(B * N * ldy));
      auto want = y0;
      test::ref_token_shift(x.data(), ldx, want.data(), ldy, B, N, cs.D, cs.hs, cs.d);
      for_each_config([&] {
        auto got = y0;
        k::token_shift(x.data(), ldx, got.data(), ldy, B, N, cs.D, cs.hs, cs.d);
        expect_close(got, want, B * N, cs.D, ldy, 0.0,
                     "N " + std::to_string(N) + " D " + std::to_string(cs.D) + " hs " +
                         std::to_string(cs.hs) + " d " + std::to_string(cs.d));
      });
    }
  std::vector<float> x(64), y(64);
  EXPECT_THROW(k::token_shift(x.data(), 64, y.data(), 64, 1, 1, 64, 7, 1), Error);
}

// ------------------------------------------------------------------ depthwise causal conv

TEST(KernelsSeq, DwconvCausal) {
  for (int64_t Kw : {4, 1, 3, 5})
    for (int64_t N : {1, 2, 37, 50})
      for (int64_t C : {1, 7, 33, 100})
        for (bool silu : {false, true})
          for (bool reverse : {false, true}) {
            const int64_t B = 2, ldx = C + 2, ldy = C + 5;
            const auto x = rand_vec(size_t(B * N * ldx), -2, 2);
            const auto W = rand_vec(size_t(C * Kw)), bias = rand_vec(size_t(C));
            const auto y0 = rand_vec(size_t(B * N * ldy));
            auto want = y0;
            test::ref_dwconv_causal(x.data(), ldx, want.data(), ldy, B, N, C, W.data(), Kw,
                                    bias.data(), silu, reverse);
            const std::string what = "Kw " + std::to_string(Kw) + " N " + std::to_string(N) +
                                     " C " + std::to_string(C) + (silu ? " silu" : "") +
                                     (reverse ? " reverse" : "");
            for_each_config([&] {
              auto got = y0;
              k::dwconv_causal(x.data(), ldx, got.data(), ldy, B, N, C, W.data(), Kw, bias.data(),
                               silu, reverse);
              // Kw + 1 float terms: a few ulps of the largest output
              expect_close(got, want, B * N, C, ldy, 1e-6, what);
            });
          }
}

// ------------------------------------------------------------------ WKV-6

namespace {
struct WkvData {
  int64_t B, N, D, hs, ld;
  std::vector<float> r, k, v, w, u;
  WkvData(int64_t B_, int64_t N_, int64_t D_, int64_t hs_, int64_t pad)
      : B(B_), N(N_), D(D_), hs(hs_), ld(D_ + pad) {
    const size_t n = size_t(B * N * ld);
    r = rand_vec(n), k = rand_vec(n), v = rand_vec(n), u = rand_vec(size_t(D));
    // w: raw decay input, e = exp(-exp(w)) in (0.19, 0.95): memories of ~1..20 steps
    w = rand_vec(n, -3.f, 0.5f);
  }
  std::vector<float> ref(bool bidi, bool brute, const std::vector<float>& y0, int64_t ldy) const {
    auto y = y0;
    auto f = brute ? test::ref_wkv6_brute : test::ref_wkv6_scan;
    f(r.data(), ld, k.data(), ld, v.data(), ld, w.data(), ld, u.data(), y.data(), ldy, B, N, D, hs,
      bidi);
    return y;
  }
};
}  // namespace

// The two references agree: the scans of kernels.h are mixers.md's closed-form sum.
TEST(KernelsSeq, Wkv6ScanReferenceIsTheClosedForm) {
  for (bool bidi : {false, true})
    for (int64_t N : {1, 2, 9, 16}) {
      WkvData dat(2, N, 16, 8, 3);
      const std::vector<float> y0(size_t(2 * N * 16), 0.f);
      const auto a = dat.ref(bidi, false, y0, 16), b = dat.ref(bidi, true, y0, 16);
      EXPECT_LE(rel_err(a, b), 1e-6) << "N " << N << (bidi ? " bidirectional" : " causal");
    }
}

TEST(KernelsSeq, Wkv6AgainstBruteForce) {
  for (bool bidi : {false, true}) {
    WkvData dat(1, 20, 128, 64, 0);
    const std::vector<float> y0(size_t(20 * 128), 0.f);
    const auto want = dat.ref(bidi, true, y0, 128);
    for_each_config([&] {
      std::vector<float> y(y0.size());
      k::wkv6(dat.r.data(), 128, dat.k.data(), 128, dat.v.data(), 128, dat.w.data(), 128,
              dat.u.data(), y.data(), 128, 1, 20, 128, 64, bidi);
      EXPECT_LE(rel_err(y, want), 2e-6) << (bidi ? "bidirectional" : "causal");
    });
  }
}

TEST(KernelsSeq, Wkv6) {
  struct Case {
    int64_t D, hs;
  };
  for (Case cs : {Case{64, 64}, Case{128, 64}, Case{192, 64}, Case{12, 2}, Case{18, 6},
                  Case{200, 100}, Case{96, 48}})
    for (int64_t N : {1, 2, 37, 50})
      for (bool bidi : {false, true}) {
        const int64_t B = 2, ldy = cs.D + 7;
        WkvData dat(B, N, cs.D, cs.hs, 5);
        const auto y0 = rand_vec(size_t(B * N * ldy));
        const auto want = dat.ref(bidi, false, y0, ldy);
        const std::string what = "D " + std::to_string(cs.D) + " hs " + std::to_string(cs.hs) +
                                 " N " + std::to_string(N) + (bidi ? " bidi" : " causal");
        for_each_config([&] {
          auto got = y0;
          k::wkv6(dat.r.data(), dat.ld, dat.k.data(), dat.ld, dat.v.data(), dat.ld, dat.w.data(),
                  dat.ld, dat.u.data(), got.data(), ldy, B, N, cs.D, cs.hs, bidi);
          // Each output sums hs products r_j S_ji over a float state that itself sums ~1/(1-e)
          // (<= 20) decayed terms: a few hundred float roundings, measured <= 1e-6 of the largest
          // output.
          expect_close(got, want, B * N, cs.D, ldy, 3e-6, what);
        });
      }
  std::vector<float> x(64);
  EXPECT_THROW(k::wkv6(x.data(), 64, x.data(), 64, x.data(), 64, x.data(), 64, x.data(), x.data(),
                       64, 1, 1, 64, 63, false),
               Error);
}

// ------------------------------------------------------------------ selective scan

namespace {
void scan_case(int64_t B, int64_t N, int64_t d_inner, int64_t S, bool reverse, bool accumulate,
               bool strided) {
  k::ScanDesc d;
  d.B = B, d.N = N, d.d_inner = d_inner, d.d_state = S;
  d.reverse = reverse, d.accumulate = accumulate;
  const int64_t R = 3;  // B and C as column slices of x_proj's output [dt | B | C]
  const int64_t ldi = strided ? d_inner + 3 : d_inner, ldp = strided ? R + 2 * S : S;
  if (strided) d.ldu = d.lddelta = d.ldz = d.ldy = ldi, d.ldB = d.ldC = ldp;
  const size_t rows = size_t(B * N);
  const auto u = rand_vec(rows * ldi), z = rand_vec(rows * ldi, -3, 3);
  auto delta = rand_vec(rows * ldi, -4.f, 1.f);
  delta[0] = 25.f;  // past softplus's threshold 20: dt = x there
  if (delta.size() > 5) delta[5] = 19.5f;
  const auto dt_bias = rand_vec(size_t(d_inner)), Dskip = rand_vec(size_t(d_inner));
  // A = -exp(A_log), A_log ~ log(1..S) (Mamba's init) plus noise
  std::vector<float> A(size_t(d_inner * S));
  const auto noise = rand_vec(A.size(), -0.3f, 0.3f);
  for (int64_t c = 0; c < d_inner; ++c)
    for (int64_t s = 0; s < S; ++s)
      A[c * S + s] = -std::exp(std::log(float(s + 1)) + noise[c * S + s]);
  const auto proj = strided ? rand_vec(rows * ldp) : std::vector<float>();
  const auto Bd = strided ? std::vector<float>() : rand_vec(rows * S);
  const auto Cd = strided ? std::vector<float>() : rand_vec(rows * S);
  const float* Bm = strided ? proj.data() + R : Bd.data();
  const float* Cm = strided ? proj.data() + R + S : Cd.data();
  const auto y0 = rand_vec(rows * ldi);
  auto want = y0;
  test::ref_selective_scan(d, u.data(), delta.data(), dt_bias.data(), A.data(), Bm, Cm,
                           Dskip.data(), z.data(), want.data());
  const std::string what = "B " + std::to_string(B) + " N " + std::to_string(N) + " d_inner " +
                           std::to_string(d_inner) + " d_state " + std::to_string(S) +
                           (reverse ? " reverse" : "") + (accumulate ? " accumulate" : "") +
                           (strided ? " strided" : "");
  for_each_config([&] {
    auto got = y0;
    k::selective_scan(d, u.data(), delta.data(), dt_bias.data(), A.data(), Bm, Cm, Dskip.data(),
                      z.data(), got.data());
    // per step ~2 S float FMAs on states that decay by exp(dt A) <= 1 (a bounded, contracting
    // recurrence), plus exp/log1p within a few ulps: measured <= 1e-6 of the largest output.
    expect_close(got, want, B * N, d_inner, ldi, 3e-6, what);
  });
}
}  // namespace

TEST(KernelsSeq, SelectiveScan) {
  for (int64_t d_inner : {1, 17, 256})
    for (int64_t N : {1, 2, 37, 50})
      for (bool reverse : {false, true}) {
        scan_case(2, N, d_inner, 16, reverse, false, false);
        scan_case(2, N, d_inner, 16, reverse, true, true);
      }
}

TEST(KernelsSeq, SelectiveScanOtherStateSizes) {
  for (int64_t S : {1, 5, 20, 33})
    for (bool reverse : {false, true}) scan_case(2, 37, 17, S, reverse, S % 2 == 1, S > 10);
}

// Both directions of the Mamba mixer: y = fwd + bwd via accumulate equals the two summed.
TEST(KernelsSeq, SelectiveScanAccumulatesSecondDirection) {
  k::ScanDesc d;
  d.B = 2, d.N = 37, d.d_inner = 33;
  const size_t n = size_t(d.B * d.N * d.d_inner), m = size_t(d.B * d.N * 16);
  const auto u = rand_vec(n), delta = rand_vec(n, -4, 1), z = rand_vec(n), Bm = rand_vec(m),
             Cm = rand_vec(m), dtb = rand_vec(33), Dk = rand_vec(33),
             A = rand_vec(size_t(33 * 16), -8.f, -0.5f);
  std::vector<float> fwd(n), bwd(n), both(n);
  k::selective_scan(d, u.data(), delta.data(), dtb.data(), A.data(), Bm.data(), Cm.data(),
                    Dk.data(), z.data(), fwd.data());
  d.reverse = true;
  k::selective_scan(d, u.data(), delta.data(), dtb.data(), A.data(), Bm.data(), Cm.data(),
                    Dk.data(), z.data(), bwd.data());
  d.reverse = false;
  k::selective_scan(d, u.data(), delta.data(), dtb.data(), A.data(), Bm.data(), Cm.data(),
                    Dk.data(), z.data(), both.data());
  d.reverse = true, d.accumulate = true;
  k::selective_scan(d, u.data(), delta.data(), dtb.data(), A.data(), Bm.data(), Cm.data(),
                    Dk.data(), z.data(), both.data());
  for (size_t i = 0; i < n; ++i) ASSERT_EQ(both[i], fwd[i] + bwd[i]) << i;
}

// The private vector exp of the sequence kernels (kernels/seq_math.h, here on SSE2): within a
// few ulps of exp over the whole float range it accepts.
TEST(KernelsSeq, VectorExpIsAccurate) {
  using V = k::seq::vf<xsimd::sse2>;
  double worst = 0;
  for (float x = -87.f; x < 88.f; x += 0.000731f) {
    alignas(16) float in[4] = {x, x + 0.0002f, -x * 0.01f, x * 1e-4f}, out[4];
    k::seq::exp_v<xsimd::sse2>(V::load_aligned(in)).store_aligned(out);
    for (int l = 0; l < 4; ++l) {
      const double want = std::exp(double(in[l]));
      worst = std::max(worst, std::fabs(out[l] - want) / want);
    }
  }
  EXPECT_LE(worst, 3e-7);  // 2.5 ulps of float (2^-23 = 1.19e-7)
  // Beyond the clamp: tiny but finite below, large but finite above.
  alignas(16) float in[4] = {-200.f, -88.f, 100.f, 0.f}, out[4];
  k::seq::exp_v<xsimd::sse2>(V::load_aligned(in)).store_aligned(out);
  EXPECT_LT(out[0], 2e-38f);
  EXPECT_LT(out[1], 2e-38f);
  EXPECT_GT(out[2], 1e38f);
  EXPECT_TRUE(std::isfinite(out[2]));
  EXPECT_EQ(out[3], 1.f);
}

// The optional inputs: no dt_bias, D skip or gate (scan), no bias (dwconv).
TEST(KernelsSeq, OptionalInputsMayBeNull) {
  k::ScanDesc d;
  d.B = 2, d.N = 37, d.d_inner = 33;
  const size_t n = size_t(d.B * d.N * d.d_inner), m = size_t(d.B * d.N * 16);
  const auto u = rand_vec(n), delta = rand_vec(n, -4, 1), Bm = rand_vec(m), Cm = rand_vec(m),
             A = rand_vec(size_t(33 * 16), -8.f, -0.5f);
  std::vector<float> want(n), x = rand_vec(n), W = rand_vec(33 * 4), wantc(n);
  test::ref_selective_scan(d, u.data(), delta.data(), nullptr, A.data(), Bm.data(), Cm.data(),
                           nullptr, nullptr, want.data());
  test::ref_dwconv_causal(x.data(), 33, wantc.data(), 33, 2, 37, 33, W.data(), 4, nullptr, true,
                          false);
  for_each_config([&] {
    std::vector<float> got(n), gotc(n);
    k::selective_scan(d, u.data(), delta.data(), nullptr, A.data(), Bm.data(), Cm.data(), nullptr,
                      nullptr, got.data());
    expect_close(got, want, 1, int64_t(n), int64_t(n), 3e-6, "scan without dt_bias, D, z");
    k::dwconv_causal(x.data(), 33, gotc.data(), 33, 2, 37, 33, W.data(), 4, nullptr, true, false);
    expect_close(gotc, wantc, 1, int64_t(n), int64_t(n), 1e-6, "dwconv without bias");
  });
}

TEST(KernelsSeq, RejectsAliasing) {
  std::vector<float> x(64 * 4);
  EXPECT_THROW(k::token_shift(x.data(), 64, x.data(), 64, 1, 4, 64, 64, 1), Error);
  EXPECT_THROW(k::wkv6(x.data(), 64, x.data(), 64, x.data(), 64, x.data(), 64, x.data(), x.data(),
                       64, 1, 4, 64, 64, false),
               Error);
  k::ScanDesc d;
  EXPECT_THROW(k::selective_scan(d, x.data(), x.data() + 1, nullptr, x.data(), x.data(), x.data(),
                                 nullptr, nullptr, x.data()),
               Error);
  EXPECT_THROW(
      k::dwconv_causal(x.data(), 1, x.data(), 1, 1, 4, 1, x.data(), 4, nullptr, false, false),
      Error);
}
