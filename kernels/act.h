// Scalar activations: the one definition of each Act's math (the SIMD versions in
// act_simd.h follow these formulas term by term).
#pragma once
#include <cmath>

#include "kernels/kernels.h"

namespace tmo::k::detail {

// Abramowitz & Stegun 7.1.26 (Handbook of Mathematical Functions, 1964): p and a1..a5.
inline constexpr float kGeluP = 0.3275911f, kGeluA1 = 0.254829592f, kGeluA2 = -0.284496736f,
                       kGeluA3 = 1.421413741f, kGeluA4 = -1.453152027f, kGeluA5 = 1.061405429f;
inline constexpr float kSqrtHalf = 0.70710678118654752f;

// u is capped at 16, past which exp(-u^2) < 1e-111 is 0 in float anyway: so t stays
// finite and nonzero, and gelu(+inf) = +inf (gelu(-inf) = -inf * 0 = NaN, as in the formula).
inline constexpr float kGeluUMax = 16.f;

inline float gelu_scalar(float x) {
  const float u = std::fmin(std::fabs(x) * kSqrtHalf, kGeluUMax), t = 1.f / (1.f + kGeluP * u);
  const float poly = t * (kGeluA1 + t * (kGeluA2 + t * (kGeluA3 + t * (kGeluA4 + t * kGeluA5))));
  const float h = 0.5f * poly * std::exp(-u * u);
  return x * (x >= 0.f ? 1.f - h : h);
}

//   gelu(x)       = x Phi(x), Phi(x) = (1 + erf(x / sqrt 2)) / 2       (PyTorch's default)
//                   erf from Abramowitz & Stegun 7.1.26, as in PyTorch's vectorised CPU
//                   kernel: with u = |x| / sqrt 2, t = 1 / (1 + p u),
//                   E = t (a1 + t (a2 + t (a3 + t (a4 + t a5)))) exp(-u^2) = 1 - erf(u) + e,
//                   |e| <= 1.5e-7; Phi = 1 - E/2 (x >= 0) or E/2 (x < 0)
//   silu(x)       = x * sigmoid(x)
//   quick_gelu(x) = x * sigmoid(1.702 x)             (CLIP)
//   relu_sq(x)    = max(x, 0)^2
//   sigmoid(x)    = 1 / (1 + exp(-x))
//   tanh(x)       (RWKV's low-rank mixes)
inline float act_scalar(float x, Act a) {
  switch (a) {
    case Act::gelu:
      return gelu_scalar(x);
    case Act::silu:
      return x / (1.f + std::exp(-x));
    case Act::quick_gelu:
      return x / (1.f + std::exp(-1.702f * x));
    case Act::relu:
      return x > 0.f ? x : 0.f;
    case Act::relu_sq:
      return x > 0.f ? x * x : 0.f;
    case Act::sigmoid:
      return 1.f / (1.f + std::exp(-x));
    case Act::tanh:
      return std::tanh(x);
    case Act::none:
      return x;
  }
  return x;
}

}  // namespace tmo::k::detail
