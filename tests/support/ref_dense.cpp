#include "support/ref_dense.h"

#include <algorithm>
#include <cmath>
#include <random>

namespace tmo::test {

double ref_act(double x, k::Act a) {
  switch (a) {
    case k::Act::gelu:
      return 0.5 * x * (1.0 + std::erf(x / std::sqrt(2.0)));
    case k::Act::silu:
      return x / (1.0 + std::exp(-x));
    case k::Act::quick_gelu:
      return x / (1.0 + std::exp(-1.702 * x));
    case k::Act::relu:
      return std::max(x, 0.0);
    case k::Act::relu_sq:
      return std::max(x, 0.0) * std::max(x, 0.0);
    case k::Act::sigmoid:
      return 1.0 / (1.0 + std::exp(-x));
    case k::Act::tanh:
      return std::tanh(x);
    case k::Act::none:
      return x;
  }
  return x;
}

std::vector<float> ref_matmul(const float* X, int64_t ldx, const float* W, const float* bias,
                              int64_t M, int64_t K, int64_t N, k::Act act, const float* R,
                              int64_t ldr) {
  std::vector<float> y(size_t(M * N));
  for (int64_t m = 0; m < M; ++m)
    for (int64_t n = 0; n < N; ++n) {
      double s = bias ? bias[n] : 0.0;
      for (int64_t kk = 0; kk < K; ++kk) s += double(X[m * ldx + kk]) * W[n * K + kk];
      s = ref_act(s, act);
      if (R) s += R[m * ldr + n];
      y[size_t(m * N + n)] = float(s);
    }
  return y;
}

namespace {
void stats(const float* x, int64_t n, double eps, double& mean, double& rstd) {
  double s = 0, q = 0;
  for (int64_t i = 0; i < n; ++i) s += x[i];
  mean = s / double(n);
  for (int64_t i = 0; i < n; ++i) q += (x[i] - mean) * (x[i] - mean);
  rstd = 1.0 / std::sqrt(q / double(n) + eps);
}
}  // namespace

std::vector<float> ref_layernorm(const float* x, int64_t ldx, int64_t rows, int64_t C,
                                 const float* gamma, const float* beta, double eps) {
  std::vector<float> y(size_t(rows * C));
  for (int64_t r = 0; r < rows; ++r) {
    double mean, rstd;
    stats(x + r * ldx, C, eps, mean, rstd);
    for (int64_t c = 0; c < C; ++c)
      y[size_t(r * C + c)] =
          float((x[r * ldx + c] - mean) * rstd * (gamma ? gamma[c] : 1.0) + (beta ? beta[c] : 0.0));
  }
  return y;
}

std::vector<float> ref_adaln(const float* x, int64_t ldx, int64_t rows, int64_t C,
                             int64_t rows_per_item, const float* ss, int64_t ld_ss, double eps,
                             bool silu) {
  std::vector<float> y(size_t(rows * C));
  for (int64_t r = 0; r < rows; ++r) {
    const float* sc = ss + (r / rows_per_item) * ld_ss;
    double mean, rstd;
    stats(x + r * ldx, C, eps, mean, rstd);
    for (int64_t c = 0; c < C; ++c) {
      double v = (x[r * ldx + c] - mean) * rstd * (1.0 + sc[c]) + sc[C + c];
      y[size_t(r * C + c)] = float(silu ? ref_act(v, k::Act::silu) : v);
    }
  }
  return y;
}

std::vector<float> ref_groupnorm(const float* x, int64_t ldx, int64_t rows, int64_t C,
                                 int64_t groups, const float* gamma, const float* beta,
                                 double eps) {
  std::vector<float> y(size_t(rows * C));
  const int64_t gs = C / groups;
  for (int64_t r = 0; r < rows; ++r)
    for (int64_t g = 0; g < groups; ++g) {
      double mean, rstd;
      stats(x + r * ldx + g * gs, gs, eps, mean, rstd);
      for (int64_t c = g * gs; c < (g + 1) * gs; ++c)
        y[size_t(r * C + c)] = float((x[r * ldx + c] - mean) * rstd * gamma[c] + beta[c]);
    }
  return y;
}

std::vector<float> ref_softmax(const float* x, int64_t ld, int64_t rows, int64_t cols) {
  std::vector<float> y(size_t(rows * cols));
  for (int64_t r = 0; r < rows; ++r) {
    double mx = -INFINITY, s = 0;
    for (int64_t c = 0; c < cols; ++c) mx = std::max(mx, double(x[r * ld + c]));
    for (int64_t c = 0; c < cols; ++c) s += std::exp(x[r * ld + c] - mx);
    for (int64_t c = 0; c < cols; ++c)
      y[size_t(r * cols + c)] = float(std::exp(x[r * ld + c] - mx) / s);
  }
  return y;
}

std::vector<float> ref_attention(const k::AttnDesc& d, const float* q, const float* kk,
                                 const float* v, const int32_t* kv_valid) {
  const int64_t hd = d.H * d.dh;
  const int64_t ldq = d.ldq ? d.ldq : hd, ldk = d.ldk ? d.ldk : hd, ldv = d.ldv ? d.ldv : hd;
  const double scale = d.scale != 0 ? d.scale : 1.0 / std::sqrt(double(d.dh));
  std::vector<float> o(size_t(d.B * d.Nq * hd));
  std::vector<double> logit(size_t(d.Nk));
  for (int64_t b = 0; b < d.B; ++b)
    for (int64_t h = 0; h < d.H; ++h)
      for (int64_t n = 0; n < d.Nq; ++n) {
        // logits of the keys that are not masked, plus the zero key
        std::vector<int64_t> keys;
        for (int64_t m = 0; m < d.Nk; ++m) {
          if (kv_valid && m >= kv_valid[b]) continue;
          if (d.causal && m > n) continue;
          keys.push_back(m);
        }
        double mx = d.zero_attn ? 0.0 : -INFINITY;
        for (int64_t m : keys) {
          double s = 0;
          for (int64_t c = 0; c < d.dh; ++c)
            s += double(q[(b * d.Nq + n) * ldq + h * d.dh + c]) *
                 kk[(b * d.Nk + m) * ldk + h * d.dh + c];
          logit[size_t(m)] = s * scale;
          mx = std::max(mx, logit[size_t(m)]);
        }
        double l = d.zero_attn ? std::exp(-mx) : 0.0;
        for (int64_t m : keys) l += std::exp(logit[size_t(m)] - mx);
        for (int64_t c = 0; c < d.dh; ++c) {
          double acc = 0;
          for (int64_t m : keys)
            acc += std::exp(logit[size_t(m)] - mx) * v[(b * d.Nk + m) * ldv + h * d.dh + c];
          o[size_t((b * d.Nq + n) * hd + h * d.dh + c)] = l > 0 ? float(acc / l) : 0.f;
        }
      }
  return o;
}

std::vector<float> ref_conv1d(const k::Conv1dDesc& d, int64_t T, const float* x, const float* W,
                              const float* bias, const float* R) {
  std::vector<float> y(size_t(d.B * T * d.Cout));
  const int64_t half = (d.Kw - 1) / 2;
  for (int64_t b = 0; b < d.B; ++b)
    for (int64_t t = 0; t < T; ++t)
      for (int64_t o = 0; o < d.Cout; ++o) {
        double s = bias ? bias[o] : 0.0;
        for (int64_t i = 0; i < d.Cin; ++i)
          for (int64_t j = 0; j < d.Kw; ++j) {
            const int64_t ts = t + (j - half) * d.dil;
            if (ts >= 0 && ts < T)
              s += double(W[(o * d.Cin + i) * d.Kw + j]) * x[(b * T + ts) * d.Cin + i];
          }
        s = ref_act(s, d.act);
        const size_t idx = size_t((b * T + t) * d.Cout + o);
        if (R) s += R[idx];
        y[idx] = float(s);
      }
  return y;
}

std::vector<float> random_floats(size_t n, uint32_t seed, float lo, float hi) {
  std::mt19937 g(seed);
  std::uniform_real_distribution<float> u(lo, hi);
  std::vector<float> v(n);
  for (float& x : v) x = u(g);
  return v;
}

}  // namespace tmo::test
