// Scalar activations: the one definition of each Act's math (the SIMD versions in
// act_simd.h follow these formulas term by term).
#pragma once
#include <cmath>

#include "kernels/kernels.h"

namespace tmo::k::detail {

//   gelu(x)       = x/2 * (1 + erf(x / sqrt 2))      (exact, PyTorch's default)
//   silu(x)       = x * sigmoid(x)
//   quick_gelu(x) = x * sigmoid(1.702 x)             (CLIP)
//   relu_sq(x)    = max(x, 0)^2
//   sigmoid(x)    = 1 / (1 + exp(-x))
//   tanh(x)       (RWKV's low-rank mixes)
inline float act_scalar(float x, Act a) {
  switch (a) {
    case Act::gelu:
      return 0.5f * x * (1.f + std::erf(x * 0.70710678118654752f));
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
