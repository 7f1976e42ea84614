// Element-wise kernels: OpenMP over rows, each row handled by the ISA's vector routine
// (elementwise_impl.h) or the scalar loops below.
#include <algorithm>
#include <cmath>

#include "kernels/act.h"
#include "kernels/dispatch.h"
#include "kernels/parallel.h"

namespace tmo::k {
using namespace detail;

namespace detail {
void f32_act_row_scalar(float* x, int64_t n, Act act) {
  for (int64_t i = 0; i < n; ++i) x[i] = act_scalar(x[i], act);
}
void f32_mul_act_row_scalar(const float* x, const float* g, float* y, int64_t n, Act act) {
  for (int64_t i = 0; i < n; ++i) y[i] = x[i] * act_scalar(g[i], act);
}
void f32_axpby_row_scalar(float alpha, const float* a, float beta, const float* b, float* y,
                          int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = alpha * a[i] + beta * b[i];
}
void f32_add_row_row_scalar(const float* x, const float* v, float* y, int64_t n) {
  for (int64_t i = 0; i < n; ++i) y[i] = x[i] + v[i];
}
void f32_softmax_row_scalar(float* x, int64_t n) {
  float mx = -INFINITY, s = 0.f;
  for (int64_t i = 0; i < n; ++i) mx = std::max(mx, x[i]);
  for (int64_t i = 0; i < n; ++i) s += (x[i] = std::exp(x[i] - mx));
  for (int64_t i = 0; i < n; ++i) x[i] /= s;
}
}  // namespace detail

void activation(float* x, int64_t ld, int64_t rows, int64_t cols, Act act) {
  if (act == Act::none) return;
  auto f = kernels().act_row;
  parallel_for(rows, worth_threads(rows * cols), [&](int64_t r) { f(x + r * ld, cols, act); });
}

void mul_act(const float* x, int64_t ldx, const float* g, int64_t ldg, float* y, int64_t ldy,
             int64_t rows, int64_t cols, Act act) {
  auto f = kernels().mul_act_row;
  parallel_for(rows, worth_threads(rows * cols),
               [&](int64_t r) { f(x + r * ldx, g + r * ldg, y + r * ldy, cols, act); });
}

void axpby(float alpha, const float* a, int64_t lda, float beta, const float* b, int64_t ldb,
           float* y, int64_t ldy, int64_t rows, int64_t cols) {
  auto f = kernels().axpby_row;
  parallel_for(rows, worth_threads(rows * cols),
               [&](int64_t r) { f(alpha, a + r * lda, beta, b + r * ldb, y + r * ldy, cols); });
}

void add_row(const float* x, int64_t ldx, const float* v, float* y, int64_t ldy, int64_t rows,
             int64_t cols) {
  auto f = kernels().add_row_row;
  parallel_for(rows, worth_threads(rows * cols),
               [&](int64_t r) { f(x + r * ldx, v, y + r * ldy, cols); });
}

void softmax_rows(float* x, int64_t ld, int64_t rows, int64_t cols) {
  auto f = kernels().softmax_row;
  parallel_for(rows, worth_threads(rows * cols), [&](int64_t r) { f(x + r * ld, cols); });
}

// softplus(x) = log(1 + exp(x)), and x itself above PyTorch's threshold 20.
float softplus(float x) { return x > 20.f ? x : std::log1p(std::exp(x)); }

}  // namespace tmo::k
