// timotion kernels: the compute library. It knows nothing of models.
//
// Conventions (every kernel):
//   - float32, row-major. A "matrix" is rows x cols with a leading dimension `ld` (elements
//     between the starts of consecutive rows), so a kernel can read a column slice of a wider
//     buffer (e.g. the Q, K or V third of a fused QKV projection) without a copy.
//   - Sequences are (B, N, C): B independent items of N rows each; row n of item b is at
//     base + (b * N + n) * ld.
//   - Threads: kernels parallelise with OpenMP over independent rows / items / heads and
//     use whatever omp_get_max_threads() says; they never allocate per call (scratch comes
//     from the caller or from thread-local buffers sized once).
//   - SIMD: AVX-512 or AVX2 code paths are picked at run time from CPUID (see isa()).
//     set_isa() forces one (tests run both where the machine has them).
//     Internally each path is a table of function pointers (dispatch.h), filled once; the
//     microkernels are named by type, op, tile and ISA (f32_gemm_6x4v_avx512).
// The math of each op is written above its declaration; tests/support/ref_dense.h and
// ref_seq.h have the plain scalar references each kernel is tested against.
#pragma once
#include <cstddef>
#include <cstdint>
#include <memory>

namespace tmo::k {

// ---------------------------------------------------------------- ISA dispatch
enum class Isa { scalar, avx2, avx512 };
Isa isa();              // the path in use (default: best the CPU has)
Isa best_isa();         // best the CPU supports
void set_isa(Isa isa);  // force a path (clamped to what the CPU supports)
bool cpu_has_bf16();    // AVX512-BF16 dot products available
bool cpu_has_amx();     // AMX-BF16 tiles usable (CPUID, XCR0 and Linux's permission granted)
void set_amx(bool on);  // allow AMX in bf16 Matmuls created afterwards and bf16 attention calls
                        // (default: yes, unless the environment has TIMOTION_AMX=0)
bool amx_enabled();     // cpu_has_amx() and allowed
// The f32 products' K blocking, for Matmuls created afterwards: whole K per register tile, or K
// in chunks of 128 panel rows kept in L1 (the same bits either way). The default is the CPU's,
// by measurement: chunks on Intel (+3-7 % on Sapphire Rapids), whole K elsewhere (chunks were
// 3-8 % slower on AMD Zen 5; AVX2-only CPUs unmeasured, so the original whole-K kernel).
// TIMOTION_GEMM_KC=0 or =128 in the environment overrides the default.
bool gemm_k_chunks_default();
void set_gemm_k_chunks(bool on);
bool gemm_k_chunks();
const char* isa_name(Isa isa);
// The float32 FMA peak of `threads` threads in FLOP/s, measured now (best of a few ~10 ms
// runs of independent AVX-512 FMAs); 0 without AVX-512. fma_loop: one thread's loop, iters x
// 16 x 16 FMAs (for the microbenchmark).
double peak_fma_flops(int threads);
float fma_loop(int64_t iters);
// The same for bf16 dot products (VDPBF16PS, 64 FLOP each), the bound of the bf16 matrix
// products; 0 without AVX512-BF16. bf16_dot_loop: iters x 16 x 16 of them, one thread (the
// caller checks cpu_has_bf16()).
double peak_bf16_dot_flops(int threads);
float bf16_dot_loop(int64_t iters);

// ---------------------------------------------------------------- bf16 helpers
// bf16 = upper 16 bits of a float32, round-to-nearest-even on conversion.
uint16_t f32_to_bf16(float x);
float bf16_to_f32(uint16_t x);
float f16_to_f32(uint16_t x);

// ---------------------------------------------------------------- matrix product
// Y[m, n] = epi( sum_k X[m, k] * W[n, k] + bias[n] ) (+ R[m, n])
// W is (N, K) row-major, as PyTorch's nn.Linear stores it. epi: any Act (gelu = erf form).
// Created once for a shape (weights packed into 64-column panels, bf16 if requested);
// run() many times. M may be smaller than max_M at run time. run() never allocates; it is
// not re-entrant for one object (the bf16 path converts X into a buffer the object owns).
// bf16: W and X rounded to bf16 (nearest even), products summed in float32: on AMX tiles
// where the CPU has them and amx_enabled() at construction, else AVX512-BF16 dot products,
// else the same rounding with float32 arithmetic. (The three sum in different orders.)
// (Not oneDNN's matmul primitive: its execute() allocates on every call.)
enum class Act { none, gelu, silu, quick_gelu, relu, relu_sq, sigmoid, tanh };
enum class WType { f32, bf16 };
struct MatmulDesc {
  int64_t max_M = 0, K = 0, N = 0;
  int64_t ldx = 0;  // 0 = K
  int64_t ldy = 0;  // 0 = N
  int64_t ldr = 0;  // residual leading dim, 0 = ldy
  bool bias = false;
  Act act = Act::none;
  bool residual = false;  // Y = epi(XW^T + b) + R; R may alias Y (in-place residual)
  WType wtype = WType::f32;
};
// The descriptor of a plain (max_M, K) x (N, K)^T product: dense strides, no bias, no
// epilogue, no residual (set those fields after).
inline MatmulDesc matmul_desc(int64_t max_M, int64_t K, int64_t N, WType wtype = WType::f32) {
  MatmulDesc d;
  d.max_M = max_M;
  d.K = K;
  d.N = N;
  d.wtype = wtype;
  return d;
}
// The weights of one product packed into panels for the kernel the CPU runs (f32, bf16 on
// AVX512-BF16, bf16 on AMX, or f32 rounded to bf16 when emulated), with the bias padded to
// whole panels. Immutable once made: many Matmuls (of many programs and threads) share one.
struct PackedWeights;
// W: (N, K) float32 row-major; bias: N floats or null. The pack depends on the CPU and on
// amx_enabled() now; `key()` says which layout it is (equal keys: interchangeable packs).
std::shared_ptr<const PackedWeights> pack_weights(int64_t K, int64_t N, WType wtype, const float* W,
                                                  const float* bias);
// The layout pack_weights(K, N, wtype, ...) would produce now: 0 f32, 1 bf16 (AVX512-BF16),
// 2 bf16 (AMX), 3 f32 rounded to bf16 (emulated). Part of a pack cache's key.
int pack_layout(WType wtype);
size_t packed_bytes(const PackedWeights& p);
bool packed_has_bias(const PackedWeights& p);

class Matmul {
 public:
  // W: (N, K) float32 row-major; bias: N floats (may be null if !desc.bias). Both are copied
  // or packed: the caller's buffers need not outlive the object.
  Matmul(const MatmulDesc& desc, const float* W, const float* bias);
  // Over weights packed before (shared; K, N, wtype and bias presence must match desc).
  Matmul(const MatmulDesc& desc, std::shared_ptr<const PackedWeights> packed);
  ~Matmul();
  Matmul(const Matmul&) = delete;
  Matmul& operator=(const Matmul&) = delete;
  // M <= max_M rows. R is read only when desc.residual.
  void run(const float* X, float* Y, int64_t M, const float* R = nullptr) const;
  // The bf16 products (AVX512-BF16, AMX) convert X into a (max_M, ld) bf16 buffer first: a
  // producer that can write bf16 itself fills it (columns K..ld zero) and calls
  // run_bf16_input instead of run. Null (and ld 0) on the f32 and emulated paths.
  uint16_t* bf16_input(int64_t* ld) const;
  void run_bf16_input(float* Y, int64_t M, const float* R = nullptr) const;
  // Y in bf16 instead, rounded as the conversion rounds it, into another product's
  // bf16_input (rows ldyb apart, columns N..ldyb zeroed): the f32 Y is never written. Only
  // where bf16_output() (the AVX512-BF16 kernel). X null: bf16_input is already filled.
  bool bf16_output() const;
  void run_to_bf16(const float* X, uint16_t* Yb, int64_t ldyb, int64_t M,
                   const float* R = nullptr) const;
  const MatmulDesc& desc() const;
  const char* impl_name() const;  // the kernel in use, e.g. "tmo:bf16_gemm_6x4v_avx512bf16"
  size_t scratch_bytes() const;   // the object's activation buffer (bf16), for the planner

 private:
  void run_impl(const float* X, float* Y, uint16_t* Yb, int64_t ldyb, int64_t M,
                const float* R) const;
  struct Impl;
  std::unique_ptr<Impl> impl_;
};

// ---------------------------------------------------------------- norms
// LayerNorm over the last dim: y = (x - mean) / sqrt(var + eps) * gamma + beta
// (gamma/beta may be null: no affine). x and y may alias.
void layernorm(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t rows, int64_t C,
               const float* gamma, const float* beta, float eps);
// AdaLN: y = LayerNorm(x; no affine, eps) * (1 + scale[b]) + shift[b], where row r belongs
// to item b = r / rows_per_item; scale/shift rows of item b are at ss + b * ld_ss (scale)
// and ss + b * ld_ss + C (shift) — the layout of Linear(SiLU(emb)) -> [scale | shift].
// act_silu: apply SiLU after the modulation (LPA's "AdaLN + SiLU").
void adaln(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t rows, int64_t C,
           int64_t rows_per_item, const float* ss, int64_t ld_ss, float eps, bool act_silu);
// The same y in bf16 (C <= kAdaLnBf16MaxC, on CPUs with AVX512-BF16), as a matrix product's
// conversion rounds it, into that product's bf16_input (rows ldyb apart, columns C..ldyb
// zeroed): each row goes through a buffer on the stack, never to memory in f32.
constexpr int64_t kAdaLnBf16MaxC = 4096;
bool adaln_bf16_supported(int64_t C);
void adaln_bf16(const float* x, int64_t ldx, uint16_t* yb, int64_t ldyb, int64_t rows, int64_t C,
                int64_t rows_per_item, const float* ss, int64_t ld_ss, float eps, bool act_silu);
// GroupNorm per row over G groups of C/G channels, affine per channel:
// y[g] = (x[g] - mean_g) / sqrt(var_g + eps) * gamma + beta. (RWKV's ln_x.)
void groupnorm(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t rows, int64_t C,
               int64_t groups, const float* gamma, const float* beta, float eps);

// ---------------------------------------------------------------- element-wise
// In place over a rows x cols matrix with leading dim ld.
void activation(float* x, int64_t ld, int64_t rows, int64_t cols, Act act);
// y = x * act(g) (gate; act = none is a plain product). y may alias x.
void mul_act(const float* x, int64_t ldx, const float* g, int64_t ldg, float* y, int64_t ldy,
             int64_t rows, int64_t cols, Act act);
// y = alpha * a + beta * b (all rows x cols with their own ld). y may alias a or b.
void axpby(float alpha, const float* a, int64_t lda, float beta, const float* b, int64_t ldb,
           float* y, int64_t ldy, int64_t rows, int64_t cols);
// y[r, c] = x[r, c] + v[c] (row broadcast add). y may alias x.
void add_row(const float* x, int64_t ldx, const float* v, float* y, int64_t ldy, int64_t rows,
             int64_t cols);
// softmax over each row, in place.
void softmax_rows(float* x, int64_t ld, int64_t rows, int64_t cols);
// softplus(x) = log(1 + exp(x)), with PyTorch's threshold 20 (x > 20 -> x).
float softplus(float x);

// ---------------------------------------------------------------- attention
// Multi-head scaled dot-product attention, online softmax, per item b and head h:
//   o[n] = sum_m softmax_m( q[n].k[m] * scale ) v[m]
// q rows: q + (b*Nq + n)*ldq + h*dh (likewise k, v, o) — so Q, K, V may be column slices
// of one fused QKV buffer. Options:
//   zero_attn: one extra key and value of zeros appended (PyTorch add_zero_attn): an extra
//              logit 0 in every softmax with a zero value; never masked.
//   kv_valid:  per item, keys m >= kv_valid[b] are masked (key padding); null = all valid.
//   causal:    keys m > n are masked (CLIP).
//   bf16:      on CPUs with AVX512-BF16 (isa() avx512): q, k, v rounded to bf16 (nearest
//              even), S = q.k summed in f32 (on AMX tiles where amx_enabled(), else
//              VDPBF16PS), softmax in f32, the weights P rounded to bf16, o = sum P v / sum P
//              (the rounded P, summed in f32). Any dh. Elsewhere (no AVX512-BF16, another
//              isa) the f32 kernel runs.
// A row whose keys are all masked (and no zero key) gives o = 0.
struct AttnDesc {
  int64_t B = 1, Nq = 1, Nk = 1, H = 1, dh = 64;
  int64_t ldq = 0, ldk = 0, ldv = 0, ldo = 0;  // 0 = H*dh
  float scale = 0;                             // 0 = 1/sqrt(dh)
  bool zero_attn = false, causal = false;
  bool bf16 = false;
  // set by attention_to_bf16 alone: o in bf16 there instead (rows ldob apart)
  uint16_t* ob = nullptr;
  int64_t ldob = 0;
};
void attention(const AttnDesc& d, const float* q, const float* k, const float* v, float* o,
               const int32_t* kv_valid);
// The same o in bf16, rounded as a matrix product's conversion rounds it, into that product's
// bf16_input (rows ldob apart, columns H dh .. ldob zeroed), where attention_bf16_output(d):
// d.bf16, the AVX512-BF16 kernel (not AMX's), dh a multiple of 16.
bool attention_bf16_output(const AttnDesc& d);
void attention_to_bf16(const AttnDesc& d, const float* q, const float* k, const float* v,
                       uint16_t* ob, int64_t ldob, const int32_t* kv_valid);

// ---------------------------------------------------------------- two-person sequence
// Interleave (Causal Interactive Injection + Role-Evolving Scanning):
//   X (B, 2T, 2C): X[b, 2j] = [a[b,j] | b[b,j]], X[b, 2j+1] = [b[b,j] | a[b,j]]
// a, b: (B, T, C) with leading dim lda / ldb; X contiguous (ld = 2C).
void interleave(const float* a, int64_t lda, const float* b, int64_t ldb, float* X, int64_t B,
                int64_t T, int64_t C);
// Split-sum back: a'[j] = X[2j, :C] + X[2j+1, C:], b'[j] = X[2j, C:] + X[2j+1, :C].
// X contiguous (B, 2T, 2C); outputs (B, T, C) with leading dims lda / ldb.
void split_sum(const float* X, float* a, int64_t lda, float* b, int64_t ldb, int64_t B, int64_t T,
               int64_t C);
// Both at once, as one TIMotion block's output becomes the next block's input:
//   Y = interleave(split_sum(X)), X and Y contiguous (B, 2T, 2C), distinct arrays.
void split_sum_interleave(const float* X, float* Y, int64_t B, int64_t T, int64_t C);
// y = x with rows t >= valid[b] of (B, T, C) zero (LPA zeroes padded frames); valid null: a
// copy. x == y (and ldx == ldy) zeroes in place; otherwise x and y must not overlap.
void zero_padded(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t B, int64_t T,
                 int64_t C, const int32_t* valid);

// ---------------------------------------------------------------- 1-D convolutions
// Conv1d over time on (B, T, Cin) row-major data, "same" padding (zeros), dilation dil:
//   y[b, t, o] = bias[o] + sum_{i, j<Kw} W[o, i, j] * x[b, t + (j - (Kw-1)/2) * dil, i]
// W is PyTorch's (Cout, Cin, Kw). Kw in {1, 3} (odd). Built once (weights repacked),
// run many times; act fused after the bias.
struct Conv1dDesc {
  int64_t B = 1, max_T = 1, Cin = 1, Cout = 1, Kw = 3, dil = 1;
  Act act = Act::none;
  bool residual = false;  // y += R (same layout as y)
  WType wtype = WType::f32;
};
class Conv1d {
 public:
  Conv1d(const Conv1dDesc& d, const float* W, const float* bias);
  // Over weights packed before by pack_conv1d (shared).
  Conv1d(const Conv1dDesc& d, std::shared_ptr<const PackedWeights> packed);
  // W (Cout, Cin, Kw) as PyTorch stores it, rearranged to the product's (Cout, Kw*Cin), packed.
  static std::shared_ptr<const PackedWeights> pack(const Conv1dDesc& d, const float* W,
                                                   const float* bias);
  ~Conv1d();
  Conv1d(const Conv1d&) = delete;
  Conv1d& operator=(const Conv1d&) = delete;
  // x (B, T, Cin) contiguous, y (B, T, Cout) contiguous; T <= max_T. scratch: at least
  // scratch_floats() floats (the im2col buffer), owned by the caller; none (0) when Kw = 1 or
  // the product takes bf16 input (the im2col is then written in bf16, in the product's buffer).
  void run(const float* x, float* y, int64_t T, float* scratch, const float* R = nullptr) const;
  size_t scratch_floats() const;
  size_t buffer_bytes() const;  // what the object holds besides the shared packed weights
  // Kw = 1: the product run() runs on (B T rows, y = x W^T + bias + R), for bf16 handoffs
  // (Matmul::bf16_input, run_to_bf16); null for Kw > 1.
  const Matmul* pointwise() const;

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};
// Depthwise causal conv, kernel Kw (Mamba: 4), left zero padding Kw-1, with bias, then
// optionally SiLU:  y[b,n,c] = act(bias[c] + sum_j W[c, j] * x[b, n - (Kw-1) + j, c])
// reverse: the same on the sequence reversed in n (anti-causal: reads n .. n+Kw-1),
// written back in the original order. W is (C, Kw) (PyTorch's (C, 1, Kw)).
void dwconv_causal(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t B, int64_t N,
                   int64_t C, const float* W, int64_t Kw, const float* bias, bool silu,
                   bool reverse);

// ---------------------------------------------------------------- RWKV-6
// Token shift per head (head size hs): for channel c of head h, with half = hs/2,
//   y[n, c] = x[n - d, c] if (c mod hs) <  half
//             x[n + d, c] if (c mod hs) >= half     (zero outside 0..N-1)
void token_shift(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t B, int64_t N,
                 int64_t D, int64_t hs, int64_t d);
// WKV-6 per item and head (head size hs = 64), state S[j][i] over key channel j, value i:
//   forward (n = 0..N-1):  y[n] += r[n] . (u (.) k[n] v[n]^T + S);  S = diag(e[n]) S + k[n] v[n]^T
//   backward (n = N-1..0): y[n] += r[n] . S;                       S = diag(e[n]) S + k[n] v[n]^T
// with e = exp(-exp(w)). bidirectional = both (forward's bonus term once), else forward only.
// r, k, v, w: (B, N, D) with their lds; u: (H, hs); y: (B, N, D) overwritten.
// Float32 state, one head per thread.
void wkv6(const float* r, int64_t ldr, const float* k, int64_t ldk, const float* v, int64_t ldv,
          const float* w, int64_t ldw, const float* u, float* y, int64_t ldy, int64_t B, int64_t N,
          int64_t D, int64_t hs, bool bidirectional);

// ---------------------------------------------------------------- Mamba-1 selective scan
// Per item b and channel c (d_inner channels, d_state S = 16), in order n = 0..N-1, or
// N-1..0 when reverse:
//   dt = softplus(delta[n,c] + dt_bias[c]);   h[s] = exp(dt * A[c,s]) h[s] + dt u[n,c] Bm[n,s]
//   y[n,c] = (sum_s h[s] Cm[n,s] + D[c] u[n,c]) * silu(z[n,c])
// accumulate: y += that (for the second direction); else y = that.
// A is -exp(A_log), (d_inner, S). Bm, Cm: (B, N, S) with lds (slices of x_proj's output).
struct ScanDesc {
  int64_t B = 1, N = 1, d_inner = 1, d_state = 16;
  int64_t ldu = 0, lddelta = 0, ldB = 0, ldC = 0, ldz = 0, ldy = 0;  // 0 = d_inner (B, C: d_state)
  bool reverse = false, accumulate = false;
};
void selective_scan(const ScanDesc& d, const float* u, const float* delta, const float* dt_bias,
                    const float* A, const float* Bm, const float* Cm, const float* Dskip,
                    const float* z, float* y);

}  // namespace tmo::k

// ---------------------------------------------------------------- graph helpers (modulate.cpp)
namespace tmo::k {
// Modulation half of AdaLN: y = x * (1 + ss[item, :C]) + ss[item, C:2C], item = row /
// rows_per_item.
void modulate(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t rows, int64_t C,
              int64_t rows_per_item, const float* ss, int64_t ld_ss);
// y[r, c] = a[r, c] + b[r, c] * v[c]   (RWKV's lerps: x + xx * maa). y may alias a.
void mul_col(const float* a, int64_t lda, const float* b, int64_t ldb, const float* v, float* y,
             int64_t ldy, int64_t rows, int64_t cols);
}  // namespace tmo::k

// ---------------------------------------------------------------- oneDNN matrix product
namespace tmo::k {
// The same contract as Matmul (Y = epi(X W^T + b) + R), computed by oneDNN's matmul primitive,
// created once for (max_M, K, N) with the weights reordered into its preferred layout and the
// epilogue as post-ops (eltwise, binary_add). It is the reference implementation the native
// kernels are measured against (timotion-microbench, `--matmul onednn`): oneDNN 2.6's
// execute() allocates on every call, so the sampling loop uses Matmul by default.
// It lives in its own library (timotion_onednn, kernels/matmul_onednn.cpp), which the CLI, the
// tests and the benchmarks link and libtimotion.so does not: the engine reaches it only through
// make_onednn_matmul, which works once register_onednn() (of that library) has run.
// What the engine sees of it: an interface with no out-of-line members, so that its type
// information is emitted wherever it is used (UBSan's vptr checks in graph/ need it) and
// nothing of oneDNN is linked unless timotion_onednn is.
class ExternalMatmul {
 public:
  virtual ~ExternalMatmul() = default;
  virtual void run(const float* X, float* Y, int64_t M, const float* R = nullptr) const = 0;
  virtual const char* impl_name() const = 0;
};
class OnednnMatmul final : public ExternalMatmul {
 public:
  OnednnMatmul(const MatmulDesc& desc, const float* W, const float* bias);
  ~OnednnMatmul() override;
  OnednnMatmul(const OnednnMatmul&) = delete;
  OnednnMatmul& operator=(const OnednnMatmul&) = delete;
  void run(const float* X, float* Y, int64_t M, const float* R = nullptr) const override;
  const char* impl_name() const override;  // oneDNN's implementation, e.g. "brg:avx512_core"

 private:
  struct Impl;
  std::unique_ptr<Impl> impl_;
};
using OnednnFactory = std::unique_ptr<ExternalMatmul> (*)(const MatmulDesc&, const float*,
                                                          const float*);
// Sets the factory (register_onednn() does); null removes it.
void set_onednn_factory(OnednnFactory f);
// A oneDNN product through the registered factory; throws tmo::Error when none is (a build
// without oneDNN, such as libtimotion.so).
std::unique_ptr<ExternalMatmul> make_onednn_matmul(const MatmulDesc& d, const float* W,
                                                   const float* bias);
// In timotion_onednn: registers OnednnMatmul as the factory.
void register_onednn();
}  // namespace tmo::k
