#include "support/ref_seq.h"

#include <cmath>

namespace tmo::test {

void ref_interleave(const float* a, int64_t lda, const float* b, int64_t ldb, float* X, int64_t B,
                    int64_t T, int64_t C) {
  // X[b, 2j] = [a_j | b_j],  X[b, 2j+1] = [b_j | a_j]
  for (int64_t i = 0; i < B; ++i)
    for (int64_t j = 0; j < T; ++j)
      for (int64_t c = 0; c < C; ++c) {
        const float av = a[(i * T + j) * lda + c], bv = b[(i * T + j) * ldb + c];
        float* x0 = X + (i * 2 * T + 2 * j) * 2 * C;
        float* x1 = x0 + 2 * C;
        x0[c] = av, x0[C + c] = bv, x1[c] = bv, x1[C + c] = av;
      }
}

void ref_split_sum(const float* X, float* a, int64_t lda, float* b, int64_t ldb, int64_t B,
                   int64_t T, int64_t C) {
  // a_j = X[2j, :C] + X[2j+1, C:],  b_j = X[2j, C:] + X[2j+1, :C]
  for (int64_t i = 0; i < B; ++i)
    for (int64_t j = 0; j < T; ++j)
      for (int64_t c = 0; c < C; ++c) {
        const float* x0 = X + (i * 2 * T + 2 * j) * 2 * C;
        const float* x1 = x0 + 2 * C;
        a[(i * T + j) * lda + c] = float(double(x0[c]) + x1[C + c]);
        b[(i * T + j) * ldb + c] = float(double(x0[C + c]) + x1[c]);
      }
}

static double silu(double x) { return x / (1 + std::exp(-x)); }
static double softplus(double x) { return x > 20 ? x : std::log1p(std::exp(x)); }

void ref_dwconv_causal(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t B, int64_t N,
                       int64_t C, const float* W, int64_t Kw, const float* bias, bool silu_act,
                       bool reverse) {
  // Run the causal conv on the (possibly reversed) sequence xs[m] = x[reverse ? N-1-m : m]:
  //   ys[m] = act(bias + sum_j W[c, j] xs[m - (Kw-1) + j]),  y[reverse ? N-1-m : m] = ys[m]
  for (int64_t b = 0; b < B; ++b)
    for (int64_t m = 0; m < N; ++m)
      for (int64_t c = 0; c < C; ++c) {
        double acc = bias ? bias[c] : 0.0;
        for (int64_t j = 0; j < Kw; ++j) {
          const int64_t p = m - (Kw - 1) + j;
          if (p < 0 || p >= N) continue;
          const int64_t src = reverse ? N - 1 - p : p;
          acc += double(W[c * Kw + j]) * x[(b * N + src) * ldx + c];
        }
        const int64_t dst = reverse ? N - 1 - m : m;
        y[(b * N + dst) * ldy + c] = float(silu_act ? silu(acc) : acc);
      }
}

void ref_token_shift(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t B, int64_t N,
                     int64_t D, int64_t hs, int64_t d) {
  for (int64_t b = 0; b < B; ++b)
    for (int64_t n = 0; n < N; ++n)
      for (int64_t c = 0; c < D; ++c) {
        const int64_t src = (c % hs) < hs / 2 ? n - d : n + d;
        y[(b * N + n) * ldy + c] = (src >= 0 && src < N) ? x[(b * N + src) * ldx + c] : 0.f;
      }
}

void ref_wkv6_scan(const float* r, int64_t ldr, const float* k, int64_t ldk, const float* v,
                   int64_t ldv, const float* w, int64_t ldw, const float* u, float* y, int64_t ldy,
                   int64_t B, int64_t N, int64_t D, int64_t hs, bool bidirectional) {
  std::vector<double> S(hs * hs), out(N * hs);
  for (int64_t b = 0; b < B; ++b)
    for (int64_t h = 0; h < D / hs; ++h) {
      auto at = [&](const float* p, int64_t ld, int64_t n, int64_t j) {
        return double(p[(b * N + n) * ld + h * hs + j]);
      };
      std::fill(out.begin(), out.end(), 0.0);
      for (int dir = 0; dir < (bidirectional ? 2 : 1); ++dir) {
        std::fill(S.begin(), S.end(), 0.0);
        for (int64_t t = 0; t < N; ++t) {
          const int64_t n = dir == 0 ? t : N - 1 - t;
          // y[n] += r[n] . ([forward] u (.) k[n] v[n]^T + S);  S = diag(e[n]) S + k[n] v[n]^T
          for (int64_t i = 0; i < hs; ++i) {
            double acc = 0;
            for (int64_t j = 0; j < hs; ++j) {
              double kv =
                  dir == 0 ? double(u[h * hs + j]) * at(k, ldk, n, j) * at(v, ldv, n, i) : 0.0;
              acc += at(r, ldr, n, j) * (kv + S[j * hs + i]);
            }
            out[n * hs + i] += acc;
          }
          for (int64_t j = 0; j < hs; ++j) {
            const double e = std::exp(-std::exp(at(w, ldw, n, j)));
            for (int64_t i = 0; i < hs; ++i)
              S[j * hs + i] = e * S[j * hs + i] + at(k, ldk, n, j) * at(v, ldv, n, i);
          }
        }
      }
      for (int64_t n = 0; n < N; ++n)
        for (int64_t i = 0; i < hs; ++i) y[(b * N + n) * ldy + h * hs + i] = float(out[n * hs + i]);
    }
}

void ref_wkv6_brute(const float* r, int64_t ldr, const float* k, int64_t ldk, const float* v,
                    int64_t ldv, const float* w, int64_t ldw, const float* u, float* y, int64_t ldy,
                    int64_t B, int64_t N, int64_t D, int64_t hs, bool bidirectional) {
  for (int64_t b = 0; b < B; ++b)
    for (int64_t h = 0; h < D / hs; ++h) {
      auto at = [&](const float* p, int64_t ld, int64_t n, int64_t j) {
        return double(p[(b * N + n) * ld + h * hs + j]);
      };
      auto e = [&](int64_t p, int64_t j) { return std::exp(-std::exp(at(w, ldw, p, j))); };
      for (int64_t n = 0; n < N; ++n)
        for (int64_t i = 0; i < hs; ++i) {
          double yi = 0;
          for (int64_t j = 0; j < hs; ++j) {
            double inner = double(u[h * hs + j]) * at(k, ldk, n, j) * at(v, ldv, n, i);
            for (int64_t m = 0; m < N; ++m) {
              if (m == n || (m > n && !bidirectional)) continue;
              double decay = 1;  // prod over p strictly between m and n
              for (int64_t p = std::min(m, n) + 1; p < std::max(m, n); ++p) decay *= e(p, j);
              inner += at(k, ldk, m, j) * at(v, ldv, m, i) * decay;
            }
            yi += at(r, ldr, n, j) * inner;
          }
          y[(b * N + n) * ldy + h * hs + i] = float(yi);
        }
    }
}

void ref_selective_scan(const k::ScanDesc& d0, const float* u, const float* delta,
                        const float* dt_bias, const float* A, const float* Bm, const float* Cm,
                        const float* Dskip, const float* z, float* y) {
  k::ScanDesc d = d0;
  const int64_t S = d.d_state;
  for (int64_t* ld : {&d.ldu, &d.lddelta, &d.ldz, &d.ldy})
    if (*ld == 0) *ld = d.d_inner;
  for (int64_t* ld : {&d.ldB, &d.ldC})
    if (*ld == 0) *ld = S;
  std::vector<double> h(S);
  for (int64_t b = 0; b < d.B; ++b)
    for (int64_t c = 0; c < d.d_inner; ++c) {
      std::fill(h.begin(), h.end(), 0.0);
      for (int64_t t = 0; t < d.N; ++t) {
        const int64_t row = b * d.N + (d.reverse ? d.N - 1 - t : t);
        const double un = u[row * d.ldu + c];
        // dt = softplus(delta + dt_bias); h[s] = exp(dt A[c,s]) h[s] + dt u Bm[s]
        const double dt = softplus(double(delta[row * d.lddelta + c]) + (dt_bias ? dt_bias[c] : 0));
        double acc = (Dskip ? Dskip[c] : 0.0) * un;
        for (int64_t s = 0; s < S; ++s) {
          h[s] = std::exp(dt * A[c * S + s]) * h[s] + dt * un * Bm[row * d.ldB + s];
          acc += h[s] * Cm[row * d.ldC + s];
        }
        // y = (sum_s h[s] Cm[s] + D u) * silu(z)
        if (z) acc *= silu(z[row * d.ldz + c]);
        float& yo = y[row * d.ldy + c];
        yo = float(d.accumulate ? yo + acc : acc);
      }
    }
}

}  // namespace tmo::test
