// Matmul: Y = act(X W^T + bias) (+ R) on weights packed once into 64-column panels.
//
// Why not oneDNN's matmul primitive: its execute() heap-allocates on every call (7 small
// allocations for the argument maps of its execution context, measured with oneDNN 2.6.3),
// and the sampling loop must make none. The register-blocked kernels here (gemm_impl.h,
// gemm_bf16.avx512.cpp) allocate nothing in run().
//
// Packed layout: panel p holds columns n = 64p .. 64p+63 (zero beyond N):
//   f32:  Wp[p][k][c]        = W[64p + c][k]
//   bf16: Wp[p][k/2][c][k%2] = bf16(W[64p + c][k])   (K padded to even with zeros)
//   AMX (bf16 on CPUs with tiles): the same bf16 panels, K padded to a multiple of 32.
// The microkernel (kernel table, dispatch.h) is chosen when the Matmul is made, and
// impl_name() is "tmo:" and its name.
// Work split: tasks of (48 rows, 64 with AMX) x (2 panels), handed out dynamically to the
// OpenMP threads.
#include <algorithm>
#include <atomic>
#include <string>

#include "kernels/act.h"
#include "kernels/aligned.h"
#include "kernels/dispatch.h"
#include "kernels/error.h"
#include "kernels/parallel.h"

namespace tmo::k {
using namespace detail;

namespace detail {
// Reference loop over the packed f32 panels (Isa::scalar).
void f32_gemm_1x1_scalar(const GemmArgs& g, int64_t m0, int64_t m1, int64_t p0, int64_t p1) {
  const float* W = static_cast<const float*>(g.Wp);
  for (int64_t m = m0; m < m1; ++m)
    for (int64_t n = p0 * kPanel; n < std::min(p1 * kPanel, g.N); ++n) {
      const float* w = W + (n / kPanel) * g.K * kPanel + n % kPanel;
      float s = 0.f;
      for (int64_t k = 0; k < g.K; ++k) s += g.X[m * g.ldx + k] * w[k * kPanel];
      float v = act_scalar(s + g.bias[n], g.act);
      if (g.R) v += g.R[m * g.ldr + n];
      g.Y[m * g.ldy + n] = v;
    }
}
}  // namespace detail

namespace {
enum class Mode { f32, bf16_hw, bf16_amx, bf16_emulated };
constexpr int64_t kTaskRows = 48, kTaskRowsAmx = 64, kTaskPanels = 2;

float bf16_round(float x) { return bf16_to_f32(f32_to_bf16(x)); }

Mode mode_for(WType wtype) {
  if (wtype != WType::bf16) return Mode::f32;
  const KernelTable& t = kernels();
  return !t.bf16_gemm.run                       ? Mode::bf16_emulated
         : t.bf16_gemm_amx.run && amx_enabled() ? Mode::bf16_amx
                                                : Mode::bf16_hw;
}
bool takes_bf16(Mode m) { return m == Mode::bf16_hw || m == Mode::bf16_amx; }
}  // namespace

struct PackedWeights {
  Mode mode = Mode::f32;
  int64_t K = 0, N = 0, P = 0, Kp = 0;
  bool has_bias = false;
  Aligned<float> Wf, bias;  // f32 panels (also the bf16-rounded ones when emulated)
  Aligned<uint16_t> Wb;     // bf16 panels
};

int pack_layout(WType wtype) { return int(mode_for(wtype)); }
size_t packed_bytes(const PackedWeights& p) {
  return p.Wf.size() * sizeof(float) + p.bias.size() * sizeof(float) +
         p.Wb.size() * sizeof(uint16_t);
}

bool packed_has_bias(const PackedWeights& p) { return p.has_bias; }

std::shared_ptr<const PackedWeights> pack_weights(int64_t K, int64_t N, WType wtype, const float* W,
                                                  const float* bias) {
  if (K <= 0 || N <= 0)
    throw Error("matmul: bad weight shape K=" + std::to_string(K) + " N=" + std::to_string(N));
  if (!W) throw Error("matmul: missing weights");
  auto pw = std::make_shared<PackedWeights>();
  PackedWeights& I = *pw;
  I.K = K, I.N = N, I.mode = mode_for(wtype), I.has_bias = bias != nullptr;
  I.P = (N + kPanel - 1) / kPanel;
  I.bias.resize(I.P * kPanel);
  if (bias) std::copy(bias, bias + N, I.bias.data());
  if (takes_bf16(I.mode)) {
    const int64_t kq = I.mode == Mode::bf16_amx ? 32 : 2;  // whole A tiles for AMX, else pairs
    I.Kp = (K + kq - 1) / kq * kq;
    I.Wb.resize(I.P * I.Kp * kPanel);
    for (int64_t n = 0; n < N; ++n)
      for (int64_t k = 0; k < K; ++k)
        I.Wb[((n / kPanel) * (I.Kp / 2) + k / 2) * kPanel * 2 + (n % kPanel) * 2 + k % 2] =
            f32_to_bf16(W[n * K + k]);
  } else {
    I.Wf.resize(I.P * K * kPanel);
    const bool round = I.mode == Mode::bf16_emulated;
    for (int64_t n = 0; n < N; ++n)
      for (int64_t k = 0; k < K; ++k) {
        const float w = W[n * K + k];
        I.Wf[((n / kPanel) * K + k) * kPanel + n % kPanel] = round ? bf16_round(w) : w;
      }
  }
  return pw;
}

struct Matmul::Impl {
  MatmulDesc d;
  std::shared_ptr<const PackedWeights> w;
  Mode mode = Mode::f32;
  Aligned<uint16_t> Xb;  // the activations converted per run (bf16 paths)
  Aligned<float> Xr;     // bf16-rounded activations (emulated bf16)
  GemmKernel kernel;     // the microkernel run() calls
  decltype(KernelTable::f32_to_bf16_rows) to_bf16 = nullptr;
  std::string name;
  bool takes_bf16() const { return k::takes_bf16(mode); }
};

Matmul::Matmul(const MatmulDesc& desc, const float* W, const float* bias)
    : Matmul(desc, pack_weights(desc.K, desc.N, desc.wtype, W, desc.bias ? bias : nullptr)) {
  if (desc.bias && !bias) throw Error("matmul: missing weights or bias");
}

Matmul::Matmul(const MatmulDesc& desc, std::shared_ptr<const PackedWeights> packed)
    : impl_(std::make_unique<Impl>()) {
  Impl& I = *impl_;
  I.d = desc;
  MatmulDesc& d = I.d;
  if (d.max_M <= 0 || d.K <= 0 || d.N <= 0)
    throw Error("matmul: bad shape max_M=" + std::to_string(d.max_M) + " K=" + std::to_string(d.K) +
                " N=" + std::to_string(d.N));
  if (d.ldx == 0) d.ldx = d.K;
  if (d.ldy == 0) d.ldy = d.N;
  if (d.ldr == 0) d.ldr = d.ldy;
  if (d.ldx < d.K || d.ldy < d.N || d.ldr < d.N) throw Error("matmul: leading dimension too small");
  if (!packed) throw Error("matmul: missing weights or bias");
  if (packed->K != d.K || packed->N != d.N || packed->has_bias != d.bias ||
      int(packed->mode) != pack_layout(d.wtype))
    throw Error("matmul: packed weights do not match the product's shape or precision");
  I.w = std::move(packed);
  I.mode = I.w->mode;
  const KernelTable& t = kernels();
  if (I.takes_bf16()) {
    const bool amx = I.mode == Mode::bf16_amx;
    // AMX reads whole 16-row tiles of X: rows up to max_M rounded up to 32 (their values
    // reach only output rows that are not stored).
    I.Xb.resize(size_t(amx ? (d.max_M + 31) / 32 * 32 : d.max_M) * size_t(I.w->Kp));
    I.kernel = amx ? t.bf16_gemm_amx : t.bf16_gemm;
    I.to_bf16 = t.f32_to_bf16_rows;
  } else {
    I.kernel = gemm_k_chunks() && t.f32_gemm_kc.run ? t.f32_gemm_kc : t.f32_gemm;
  }
  I.name = std::string("tmo:") + I.kernel.name;
  if (I.mode == Mode::bf16_emulated) {
    I.Xr.resize(d.max_M * d.K);
    I.name += " (bf16-rounded inputs)";
  }
}

Matmul::~Matmul() = default;
const MatmulDesc& Matmul::desc() const { return impl_->d; }
const char* Matmul::impl_name() const { return impl_->name.c_str(); }
size_t Matmul::scratch_bytes() const {
  return impl_->Xb.size() * sizeof(uint16_t) + impl_->Xr.size() * sizeof(float);
}

uint16_t* Matmul::bf16_input(int64_t* ld) const {
  const bool bf16 = impl_->takes_bf16();
  if (ld) *ld = bf16 ? impl_->w->Kp : 0;
  return bf16 ? impl_->Xb.data() : nullptr;
}

void Matmul::run_bf16_input(float* Y, int64_t M, const float* R) const {
  if (!bf16_input(nullptr)) throw Error("matmul: run_bf16_input on a product without bf16 input");
  run_impl(nullptr, Y, nullptr, 0, M, R);
}

bool Matmul::bf16_output() const { return impl_->mode == Mode::bf16_hw; }

void Matmul::run_to_bf16(const float* X, uint16_t* Yb, int64_t ldyb, int64_t M,
                         const float* R) const {
  if (!bf16_output()) throw Error("matmul: run_to_bf16 on a product without bf16 output");
  if (!Yb || ldyb < impl_->d.N) throw Error("matmul: bf16 output missing or too narrow");
  run_impl(X, nullptr, Yb, ldyb, M, R);
}

void Matmul::run(const float* X, float* Y, int64_t M, const float* R) const {
  if (!X) throw Error("matmul: X is null");
  run_impl(X, Y, nullptr, 0, M, R);
}

// X null: the bf16 input buffer is already filled. Yb: bf16 output instead of Y.
void Matmul::run_impl(const float* X, float* Y, uint16_t* Yb, int64_t ldyb, int64_t M,
                      const float* R) const {
  Impl& I = *impl_;
  const MatmulDesc& d = I.d;
  if (M < 0 || M > d.max_M)
    throw Error("matmul: M=" + std::to_string(M) + " exceeds max_M=" + std::to_string(d.max_M));
  if (d.residual && !R) throw Error("matmul: residual expected");
  if (M == 0) return;
  GemmArgs g;
  g.X = X;
  g.ldx = d.ldx;
  g.M = M;
  g.K = d.K;
  const PackedWeights& W = *I.w;
  g.Kp = W.Kp;
  g.N = d.N;
  g.bias = W.bias.data();
  g.act = d.act;
  g.R = d.residual ? R : nullptr;
  g.ldr = d.ldr;
  g.Y = Y;
  g.ldy = d.ldy;
  g.Yb = Yb;
  g.ldyb = ldyb;
  const GemmFn gemm = I.kernel.run;
  if (I.takes_bf16()) {
    g.Xb = I.Xb.data();
    g.Wp = W.Wb.data();
  } else {
    g.Wp = W.Wf.data();
    if (I.mode == Mode::bf16_emulated) {
      g.X = I.Xr.data();
      g.ldx = d.K;
    }
  }
  const int64_t rows = I.mode == Mode::bf16_amx ? kTaskRowsAmx : kTaskRows;
  const int64_t tm = (M + rows - 1) / rows, tp = (W.P + kTaskPanels - 1) / kTaskPanels;
  const int64_t tasks = tm * tp;
  const bool par = tasks > 1 && M * d.N * d.K >= (int64_t(1) << 18);
  parallel_team(par, [&](int, int) {
    // bf16 activations: X -> Xb (or rounded f32 copy when the CPU lacks AVX512-BF16)
    if (I.takes_bf16() && X)
      team_for(M, [&](int64_t r) { I.to_bf16(X, d.ldx, I.Xb.data(), W.Kp, r, r + 1, d.K); });
    else if (I.mode == Mode::bf16_emulated)
      team_for(M, [&](int64_t r) {
        for (int64_t k = 0; k < d.K; ++k) I.Xr[r * d.K + k] = bf16_round(X[r * d.ldx + k]);
      });
    // dynamic: a descheduled thread's share is taken over
    team_for_dynamic(tasks, [&](int64_t t) {
      const int64_t m0 = (t / tp) * rows, p0 = (t % tp) * kTaskPanels;
      gemm(g, m0, std::min(M, m0 + rows), p0, std::min(W.P, p0 + kTaskPanels));
    });
    if (Yb && ldyb > d.N)  // the consumer's K padding
      team_for(
          M, [&](int64_t r) { std::fill(Yb + r * ldyb + d.N, Yb + (r + 1) * ldyb, uint16_t(0)); });
  });
}

}  // namespace tmo::k

namespace tmo::k {
namespace {
std::atomic<OnednnFactory> g_onednn{nullptr};
}
void set_onednn_factory(OnednnFactory f) { g_onednn.store(f); }
std::unique_ptr<ExternalMatmul> make_onednn_matmul(const MatmulDesc& d, const float* W,
                                                   const float* bias) {
  OnednnFactory f = g_onednn.load();
  if (!f)
    throw Error(
        "this build has no oneDNN matrix product (it is linked into the CLI, the tests "
        "and the benchmarks, not into libtimotion.so)");
  return f(d, W, bias);
}
}  // namespace tmo::k
