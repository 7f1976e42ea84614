// Conv1d over time as one matrix product:
//   im2col  Xc[b*T + t][j*Cin + i] = x[b, t + (j - (Kw-1)/2) * dil, i]   (0 outside 0..T-1)
//   weights Wr[o][j*Cin + i]       = W[o, i, j]
//   y = act(Xc Wr^T + bias) (+ R)
// Kw = 1 needs no im2col: the product reads x directly. When the product takes bf16 input
// (AVX512-BF16, AMX), the im2col is written in bf16 straight into its input buffer: one pass
// over x instead of an f32 im2col that the product then reads again to convert.
#include <algorithm>
#include <cstring>
#include <string>
#include <vector>

#include "kernels/dense_isa.h"
#include "kernels/error.h"
#include "kernels/parallel.h"

namespace tmo::k {

struct Conv1d::Impl {
  Conv1dDesc d;
  std::unique_ptr<Matmul> mm;
};

namespace {
void check_desc(const Conv1dDesc& d) {
  if (d.Kw < 1 || d.Kw % 2 == 0 || d.dil < 1)
    throw Error("conv1d: kernel width must be odd and dilation >= 1 (got Kw=" +
                std::to_string(d.Kw) + ", dil=" + std::to_string(d.dil) + ")");
  if (d.B < 1 || d.max_T < 1 || d.Cin < 1 || d.Cout < 1) throw Error("conv1d: bad shape");
}
}  // namespace

std::shared_ptr<const PackedWeights> Conv1d::pack(const Conv1dDesc& d, const float* W,
                                                  const float* bias) {
  check_desc(d);
  if (!W) throw Error("conv1d: missing weights");
  const int64_t KC = d.Kw * d.Cin;
  std::vector<float> Wr(size_t(d.Cout * KC));
  for (int64_t o = 0; o < d.Cout; ++o)
    for (int64_t i = 0; i < d.Cin; ++i)
      for (int64_t j = 0; j < d.Kw; ++j) Wr[o * KC + j * d.Cin + i] = W[(o * d.Cin + i) * d.Kw + j];
  return pack_weights(KC, d.Cout, d.wtype, Wr.data(), bias);
}

Conv1d::Conv1d(const Conv1dDesc& d, const float* W, const float* bias)
    : Conv1d(d, pack(d, W, bias)) {}

Conv1d::Conv1d(const Conv1dDesc& d, std::shared_ptr<const PackedWeights> packed)
    : impl_(std::make_unique<Impl>()) {
  check_desc(d);
  if (!packed) throw Error("conv1d: missing weights");
  impl_->d = d;
  MatmulDesc md;
  md.max_M = d.B * d.max_T;
  md.K = d.Kw * d.Cin;
  md.N = d.Cout;
  md.bias = packed_has_bias(*packed);
  md.act = d.act;
  md.residual = d.residual;
  md.wtype = d.wtype;
  impl_->mm = std::make_unique<Matmul>(md, std::move(packed));
}

Conv1d::~Conv1d() = default;

size_t Conv1d::buffer_bytes() const { return impl_->mm->scratch_bytes(); }

size_t Conv1d::scratch_floats() const {
  const Conv1dDesc& d = impl_->d;
  return d.Kw == 1 || impl_->mm->bf16_input(nullptr) ? 0 : size_t(d.B * d.max_T * d.Kw * d.Cin);
}

// im2col, every row r = b*T + t in parallel: tap(r, j, src) for each tap j, with src the
// row of x it reads (null: outside 0..T-1, zeros).
namespace {
template <class Tap>
void im2col(const Conv1dDesc& d, int64_t T, const float* x, Tap&& tap) {
  const int64_t half = (d.Kw - 1) / 2, rows = d.B * T;
  detail::parallel_for(rows, detail::worth_threads(rows * d.Kw * d.Cin), [&](int64_t r) {
    const int64_t b = r / T, t = r % T;
    for (int64_t j = 0; j < d.Kw; ++j) {
      const int64_t s = t + (j - half) * d.dil;
      tap(r, j, s < 0 || s >= T ? nullptr : x + (b * T + s) * d.Cin);
    }
  });
}
}  // namespace

const Matmul* Conv1d::pointwise() const { return impl_->d.Kw == 1 ? impl_->mm.get() : nullptr; }

void Conv1d::run(const float* x, float* y, int64_t T, float* scratch, const float* R) const {
  const Conv1dDesc& d = impl_->d;
  if (T < 1 || T > d.max_T)
    throw Error("conv1d: T=" + std::to_string(T) + " outside 1.." + std::to_string(d.max_T));
  if (d.Kw == 1) return impl_->mm->run(x, y, d.B * T, R);
  const int64_t KC = d.Kw * d.Cin, rows = d.B * T;
  const size_t cin = size_t(d.Cin);
  int64_t ld = 0;
  if (uint16_t* xb = impl_->mm->bf16_input(&ld)) {
    im2col(d, T, x, [&](int64_t r, int64_t j, const float* src) {
      uint16_t* dst = xb + r * ld + j * d.Cin;
      if (src)
        detail::f32_to_bf16_rows_avx512bf16(src, d.Cin, dst, d.Cin, 0, 1, d.Cin);
      else
        std::memset(dst, 0, sizeof(uint16_t) * cin);
      if (j == d.Kw - 1)  // K's padding
        std::memset(xb + r * ld + KC, 0, sizeof(uint16_t) * size_t(ld - KC));
    });
    return impl_->mm->run_bf16_input(y, rows, R);
  }
  if (!scratch) throw Error("conv1d: scratch buffer missing");
  im2col(d, T, x, [&](int64_t r, int64_t j, const float* src) {
    float* dst = scratch + r * KC + j * d.Cin;
    if (src)
      std::memcpy(dst, src, sizeof(float) * cin);
    else
      std::memset(dst, 0, sizeof(float) * cin);
  });
  impl_->mm->run(scratch, y, rows, R);
}

}  // namespace tmo::k
