// Every op of the graph in one place each: its shape rule, FLOPs, DOT label, the kernel
// objects it creates at compile and its executor, gathered into one table indexed by Op.
// Adding an op: an enum value and a parameter struct (graph/ops.h), a section here, a builder
// method (graph/graph.h) and its kernel (kernels/).
#include "graph/ops_impl.h"

#include <cstring>
#include <sstream>
#include <utility>

namespace tmo::g {

namespace {

void require(bool ok, const std::string& what) {
  if (!ok) throw Error("graph: " + what);
}

// a / k when it is a Dim (both coefficients divisible).
Dim div_exact(Dim a, int64_t k, const std::string& what) {
  require(k > 0 && a.per_t % k == 0 && a.c % k == 0, what);
  return Dim(a.per_t / k, a.c / k);
}

const Tensor& T(const Graph& g, const std::vector<TId>& in, size_t i) { return g.t(in[i]); }
Shape same_as(const Tensor& t) { return {t.sym_rows, t.cols}; }
bool same_shape(const Tensor& a, const Tensor& b) {
  return a.sym_rows == b.sym_rows && a.cols == b.cols;
}

// Row-by-row copy of a (rows x cols) window (the executors' strided copies).
void copy_rows(const float* x, int64_t ldx, float* y, int64_t ldy, int64_t rows, int64_t cols) {
  for (int64_t r = 0; r < rows; ++r)
    std::memcpy(y + r * ldy, x + r * ldx, sizeof(float) * size_t(cols));
}

// Operands of one executor call: the output, the inputs and their leading dimensions.
struct Args {
  const Exec& e;
  const Node& n;
  const Tensor& yo;
  float* y;
  Args(const Exec& ex, const Node& nd)
      : e(ex), n(nd), yo(ex.ts[size_t(nd.out)]), y(ex.ptr(nd.out)) {}
  float* in(size_t j) const { return e.ptr(n.in[j]); }
  int64_t ld(size_t j) const { return e.ts[size_t(n.in[j])].ld; }
  const Tensor& t(size_t j) const { return e.ts[size_t(n.in[j])]; }
};

// The pieces an op may leave out.
double no_flops(const Graph&, const Node&, int64_t) { return 0; }
std::string no_label(const Node&) { return ""; }
void no_compile(Graph&, const CompileOptions&, Node&, NodeKernels&) {}

// ---------------------------------------------------------------- matmul
Shape matmul_shape(const Graph& g, const std::vector<TId>& in, MatmulP& p, const std::string&) {
  p.K = T(g, in, 0).cols;
  require(p.N > 0, "matmul: no output columns");
  return {T(g, in, 0).sym_rows, p.N};
}
double matmul_flops(const Graph& g, const Node& n, int64_t) {
  const auto& p = n.as<MatmulP>();
  return 2.0 * double(g.t(n.in[0]).rows) * double(p.K * p.N);
}
std::string matmul_label(const Node& n) {
  const auto& p = n.as<MatmulP>();
  std::string s = "K=" + std::to_string(p.K) + " N=" + std::to_string(p.N);
  if (p.bias) s += " +bias";
  if (p.act != k::Act::none) s += " act";
  if (p.residual >= 0) s += " +residual";
  return s;
}
// Kernels share packed weights through the cache, except over graph-owned constants (they die
// with the graph, the cache may outlive it).
bool cacheable(const Graph& g, const float* W, const float* bias) {
  return !g.owns(W) && !(bias && g.owns(bias));
}
void matmul_compile(Graph& g, const CompileOptions& opt, Node& n, NodeKernels& kn) {
  const auto& p = n.as<MatmulP>();
  const Tensor& x = g.t(n.in[0]);
  k::MatmulDesc d;
  d.max_M = x.rows;
  d.K = p.K;
  d.N = p.N;
  d.ldx = x.ld;
  d.ldy = g.t(n.out).ld;
  d.bias = p.bias != nullptr;
  d.act = p.act;
  d.residual = p.residual >= 0;
  if (d.residual) d.ldr = g.t(p.residual).ld;
  d.wtype = opt.wtype;
  if (opt.onednn_matmul)
    kn.dm = k::make_onednn_matmul(d, p.W, p.bias);
  else if (opt.packs && cacheable(g, p.W, p.bias))
    kn.mm = std::make_unique<k::Matmul>(d, opt.packs->matmul(p.W, p.bias, d.K, d.N, d.wtype));
  else
    kn.mm = std::make_unique<k::Matmul>(d, p.W, p.bias);
}
// A native product over M rows, with the node's bf16 handoffs (Program::handoff_bf16): its
// input already in the product's bf16 buffer (in_bf16), its output into the next one's.
void run_product(const k::Matmul& mm, const NodeKernels& kn, const float* x, float* y, int64_t M,
                 const float* r) {
  if (kn.out_bf16)
    mm.run_to_bf16(kn.in_bf16 ? nullptr : x, kn.out_bf16, kn.out_bf16_ld, M, r);
  else if (kn.in_bf16)
    mm.run_bf16_input(y, M, r);
  else
    mm.run(x, y, M, r);
}
void matmul_run(const Exec& e, const Node& n, NodeKernels& kn) {
  Args a(e, n);
  const auto& p = n.as<MatmulP>();
  float* r = p.residual >= 0 ? e.ptr(p.residual) : nullptr;
  if (kn.dm)
    kn.dm->run(a.in(0), a.y, a.t(0).rows, r);
  else
    run_product(*kn.mm, kn, a.in(0), a.y, a.t(0).rows, r);
}

// ---------------------------------------------------------------- add_row, act, add
Shape add_row_shape(const Graph& g, const std::vector<TId>& in, AddRowP&, const std::string&) {
  return same_as(T(g, in, 0));
}
void add_row_run(const Exec& e, const Node& n, NodeKernels&) {
  Args a(e, n);
  k::add_row(a.in(0), a.ld(0), n.as<AddRowP>().v, a.y, a.yo.ld, a.yo.rows, a.yo.cols);
}

Shape act_shape(const Graph& g, const std::vector<TId>& in, ActP&, const std::string&) {
  return same_as(T(g, in, 0));
}
void act_run(const Exec& e, const Node& n, NodeKernels&) {
  Args a(e, n);
  if (a.y != a.in(0)) copy_rows(a.in(0), a.ld(0), a.y, a.yo.ld, a.yo.rows, a.yo.cols);
  k::activation(a.y, a.yo.ld, a.yo.rows, a.yo.cols, n.as<ActP>().act);
}

Shape add_shape(const Graph& g, const std::vector<TId>& in, AddP&, const std::string&) {
  require(same_shape(T(g, in, 0), T(g, in, 1)),
          "add: shapes differ (" + T(g, in, 0).name + ", " + T(g, in, 1).name + ")");
  return same_as(T(g, in, 0));
}
void add_run(const Exec& e, const Node& n, NodeKernels&) {
  Args a(e, n);
  const auto& p = n.as<AddP>();
  k::axpby(p.alpha, a.in(0), a.ld(0), p.beta, a.in(1), a.ld(1), a.y, a.yo.ld, a.yo.rows, a.yo.cols);
}

// ---------------------------------------------------------------- normalizations
Shape layernorm_shape(const Graph& g, const std::vector<TId>& in, LayerNormP&, const std::string&) {
  return same_as(T(g, in, 0));
}
void layernorm_run(const Exec& e, const Node& n, NodeKernels&) {
  Args a(e, n);
  const auto& p = n.as<LayerNormP>();
  k::layernorm(a.in(0), a.ld(0), a.y, a.yo.ld, a.yo.rows, a.yo.cols, p.gamma, p.beta, p.eps);
}

// k::zero_padded over the p.repeat stacked batches of p.items items: batch r reads x(r, rows)
// = (pointer, ld) and writes rows [r rows, (r + 1) rows) of y (rows = items x T).
template <class X>
void zero_padded_batches(const Exec& e, const PadRows& p, float* y, int64_t ldy, int64_t cols,
                         X x) {
  const int64_t Tn = p.T.at(e.frames), rows = p.items * Tn;
  for (int64_t r = 0; r < p.repeat; ++r) {
    const auto [xr, ldx] = x(r, rows);
    k::zero_padded(xr, ldx, y + r * rows * ldy, ldy, p.items, Tn, cols, e.slot(p.valid));
  }
}

// x (repeat * items * rows_per_item, C), ss (items, 2C)
Shape modulated_shape(const Graph& g, const std::vector<TId>& in, Dim rows_per_item, int64_t repeat,
                      const std::string& nm) {
  g.check_dim(rows_per_item, nm + ": rows_per_item");
  require(repeat >= 1, nm + ": repeat must be positive");
  const Tensor &x = T(g, in, 0), &st = T(g, in, 1);
  require(!st.sym_rows.depends_on_t() && st.sym_rows.c * repeat * rows_per_item == x.sym_rows &&
              st.cols == 2 * x.cols,
          nm + ": scale/shift must be (items, 2C), rows = repeat x items x rows_per_item");
  return same_as(x);
}
// Runs f(x, y, rows) once per stacked batch: each batch of x sees ss from its first row.
template <class F>
void per_repeat(const Args& a, int64_t repeat, F f) {
  const int64_t rows = a.yo.rows / repeat;
  for (int64_t r = 0; r < repeat; ++r)
    f(a.in(0) + r * rows * a.ld(0), a.y + r * rows * a.yo.ld, rows);
}
Shape modulate_shape(const Graph& g, const std::vector<TId>& in, ModulateP& p,
                     const std::string& nm) {
  return modulated_shape(g, in, p.rows_per_item, p.repeat, nm);
}
void modulate_run(const Exec& e, const Node& n, NodeKernels&) {
  Args a(e, n);
  const auto& p = n.as<ModulateP>();
  per_repeat(a, p.repeat, [&](const float* x, float* y, int64_t rows) {
    k::modulate(x, a.ld(0), y, a.yo.ld, rows, a.yo.cols, p.rows_per_item.at(e.frames), a.in(1),
                a.ld(1));
  });
}

Shape adaln_shape(const Graph& g, const std::vector<TId>& in, AdaLnP& p, const std::string& nm) {
  return modulated_shape(g, in, p.rows_per_item, p.repeat, nm);
}
void adaln_run(const Exec& e, const Node& n, NodeKernels& kn) {
  Args a(e, n);
  const auto& p = n.as<AdaLnP>();
  if (kn.out_bf16) {  // no zeroing (Program::handoff_bf16); each stacked batch from ss's top
    const int64_t rows = a.yo.rows / p.repeat;
    for (int64_t r = 0; r < p.repeat; ++r)
      k::adaln_bf16(a.in(0) + r * rows * a.ld(0), a.ld(0), kn.out_bf16 + r * rows * kn.out_bf16_ld,
                    kn.out_bf16_ld, rows, a.yo.cols, p.rows_per_item.at(e.frames), a.in(1), a.ld(1),
                    p.eps, p.silu);
    return;
  }
  per_repeat(a, p.repeat, [&](const float* x, float* y, int64_t rows) {
    k::adaln(x, a.ld(0), y, a.yo.ld, rows, a.yo.cols, p.rows_per_item.at(e.frames), a.in(1),
             a.ld(1), p.eps, p.silu);
  });
  if (p.zero_padded)  // zero_padded of the output, in place
    zero_padded_batches(e, p.pad, a.y, a.yo.ld, a.yo.cols, [&](int64_t r, int64_t rows) {
      return std::pair<const float*, int64_t>(a.y + r * rows * a.yo.ld, a.yo.ld);
    });
}

Shape groupnorm_shape(const Graph& g, const std::vector<TId>& in, GroupNormP& p,
                      const std::string&) {
  require(p.groups > 0 && T(g, in, 0).cols % p.groups == 0,
          "groupnorm: channels not a multiple of groups");
  return same_as(T(g, in, 0));
}
void groupnorm_run(const Exec& e, const Node& n, NodeKernels&) {
  Args a(e, n);
  const auto& p = n.as<GroupNormP>();
  k::groupnorm(a.in(0), a.ld(0), a.y, a.yo.ld, a.yo.rows, a.yo.cols, p.groups, p.gamma, p.beta,
               p.eps);
}

// ---------------------------------------------------------------- gates
Shape mul_act_shape(const Graph& g, const std::vector<TId>& in, MulActP&, const std::string&) {
  require(same_shape(T(g, in, 0), T(g, in, 1)), "mul_act: shapes differ");
  return same_as(T(g, in, 0));
}
void mul_act_run(const Exec& e, const Node& n, NodeKernels&) {
  Args a(e, n);
  k::mul_act(a.in(0), a.ld(0), a.in(1), a.ld(1), a.y, a.yo.ld, a.yo.rows, a.yo.cols,
             n.as<MulActP>().act);
}

Shape mul_col_shape(const Graph& g, const std::vector<TId>& in, MulColP&, const std::string&) {
  require(same_shape(T(g, in, 0), T(g, in, 1)), "mul_col: shapes differ");
  return same_as(T(g, in, 0));
}
void mul_col_run(const Exec& e, const Node& n, NodeKernels&) {
  Args a(e, n);
  k::mul_col(a.in(0), a.ld(0), a.in(1), a.ld(1), n.as<MulColP>().v, a.y, a.yo.ld, a.yo.rows,
             a.yo.cols);
}

// ---------------------------------------------------------------- attention
// q, k, v: (items * Nq | Nk, H * dh); Nq and Nk follow from the rows.
Shape attention_shape(const Graph& g, const std::vector<TId>& in, AttentionP& p,
                      const std::string&) {
  const std::string rows_msg = "attention: rows do not match items x length";
  const k::AttnDesc& d = p.d;
  p.Nq = div_exact(T(g, in, 0).sym_rows, d.B, rows_msg);
  p.Nk = div_exact(T(g, in, 1).sym_rows, d.B, rows_msg);
  require(T(g, in, 2).sym_rows == T(g, in, 1).sym_rows, rows_msg);
  const int64_t hd = d.H * d.dh;
  require(T(g, in, 0).cols == hd && T(g, in, 1).cols == hd && T(g, in, 2).cols == hd,
          "attention: cols must be heads x head size");
  return {T(g, in, 0).sym_rows, hd};
}
// The descriptor at frame count `frames`.
k::AttnDesc attention_desc(const AttentionP& p, int64_t frames) {
  k::AttnDesc d = p.d;
  d.Nq = p.Nq.at(frames);
  d.Nk = p.Nk.at(frames);
  return d;
}
double attention_flops(const Graph&, const Node& n, int64_t frames) {
  const k::AttnDesc a = attention_desc(n.as<AttentionP>(), frames);
  return 4.0 * double(a.B * a.H * a.Nq) * double((a.Nk + (a.zero_attn ? 1 : 0)) * a.dh);
}
std::string attention_label(const Node& n) {
  const k::AttnDesc& d = n.as<AttentionP>().d;
  return "H=" + std::to_string(d.H) + " dh=" + std::to_string(d.dh) + (d.causal ? " causal" : "");
}
void attention_run(const Exec& e, const Node& n, NodeKernels& kn) {
  Args a(e, n);
  const auto& p = n.as<AttentionP>();
  k::AttnDesc d = attention_desc(p, e.frames);
  d.ldq = a.ld(0);
  d.ldk = a.ld(1);
  d.ldv = a.ld(2);
  d.ldo = a.yo.ld;
  d.bf16 = e.bf16;  // bf16 precision: bf16 attention where the CPU has AVX512-BF16
  if (kn.out_bf16)  // Program::handoff_bf16
    return k::attention_to_bf16(d, a.in(0), a.in(1), a.in(2), kn.out_bf16, kn.out_bf16_ld,
                                e.slot(p.kv_valid));
  k::attention(d, a.in(0), a.in(1), a.in(2), a.y, e.slot(p.kv_valid));
}

// ---------------------------------------------------------------- two-person sequence
// a, b: (B*T, C) each -> X (B*2T, 2C)
Shape interleave_shape(const Graph& g, const std::vector<TId>& in, InterleaveP& p,
                       const std::string&) {
  const Tensor &ta = T(g, in, 0), &tb = T(g, in, 1);
  g.check_dim(p.T, "interleave: T");
  require(ta.sym_rows == p.items * p.T && tb.sym_rows == p.items * p.T && tb.cols == ta.cols,
          "interleave: a, b must be (B*T, C)");
  p.C = ta.cols;
  return {2 * p.items * p.T, 2 * ta.cols};
}
void interleave_run(const Exec& e, const Node& n, NodeKernels&) {
  Args a(e, n);
  const auto& p = n.as<InterleaveP>();
  k::interleave(a.in(0), a.ld(0), a.in(1), a.ld(1), a.y, p.items, p.T.at(e.frames), p.C);
}

// X (B*2T, 2C) -> (2*B*T, C): rows [0, BT) = a', [BT, 2BT) = b'
Shape split_sum_shape(const Graph& g, const std::vector<TId>& in, SplitSumP& p,
                      const std::string&) {
  const Tensor& x = T(g, in, 0);
  g.check_dim(p.T, "split_sum: T");
  require(x.sym_rows == 2 * p.items * p.T && x.cols % 2 == 0, "split_sum: X must be (B*2T, 2C)");
  p.C = x.cols / 2;
  return {2 * p.items * p.T, x.cols / 2};
}
void split_sum_run(const Exec& e, const Node& n, NodeKernels&) {
  Args a(e, n);
  const auto& p = n.as<SplitSumP>();
  const int64_t Tn = p.T.at(e.frames);
  k::split_sum(a.in(0), a.y, a.yo.ld, a.y + p.items * Tn * a.yo.ld, a.yo.ld, p.items, Tn, p.C);
}

// X (B*2T, 2C) -> Y (B*2T, 2C), made by fusion only (Program::fuse_split_interleave)
Shape split_sum_interleave_shape(const Graph& g, const std::vector<TId>& in, SplitSumInterleaveP& p,
                                 const std::string&) {
  const Tensor& x = T(g, in, 0);
  require(x.sym_rows == 2 * p.items * p.T && x.cols == 2 * p.C,
          "split_sum_interleave: X must be (B*2T, 2C)");
  return same_as(x);
}
void split_sum_interleave_run(const Exec& e, const Node& n, NodeKernels&) {
  Args a(e, n);
  const auto& p = n.as<SplitSumInterleaveP>();
  k::split_sum_interleave(a.in(0), a.y, p.items, p.T.at(e.frames), p.C);
}

Shape zero_padded_shape(const Graph& g, const std::vector<TId>& in, ZeroPaddedP& p,
                        const std::string&) {
  g.check_dim(p.T, "zero_padded: T");
  require(p.repeat >= 1 && (in.size() == 1 || int64_t(in.size()) == p.repeat),
          "zero_padded: one input, or one per repeat");
  const int64_t per_input = in.size() == 1 ? p.repeat : 1;
  for (size_t i = 0; i < in.size(); ++i)
    require(
        T(g, in, i).sym_rows == per_input * p.items * p.T && T(g, in, i).cols == T(g, in, 0).cols,
        "zero_padded: rows must be (repeat x) items x T, columns alike");
  return {p.repeat * p.items * p.T, T(g, in, 0).cols};
}
void zero_padded_run(const Exec& e, const Node& n, NodeKernels&) {
  Args a(e, n);
  const bool one = n.in.size() == 1;  // one input holding every batch, or one input per batch
  zero_padded_batches(
      e, n.as<ZeroPaddedP>(), a.y, a.yo.ld, a.yo.cols, [&](int64_t r, int64_t rows) {
        const size_t j = one ? 0 : size_t(r);
        return std::pair<const float*, int64_t>(a.in(j) + (one ? r * rows * a.ld(0) : 0), a.ld(j));
      });
}

// ---------------------------------------------------------------- convolutions
// x (items*T, Cin) -> (items*T, Cout); W (Cout, Cin, Kw)
Shape conv1d_shape(const Graph& g, const std::vector<TId>& in, Conv1dP& p, const std::string&) {
  g.check_dim(p.T, "conv1d: T");
  require(T(g, in, 0).sym_rows == p.items * p.T, "conv1d: rows must be items x T");
  p.Cin = T(g, in, 0).cols;
  return {p.items * p.T, p.Cout};
}
double conv1d_flops(const Graph&, const Node& n, int64_t frames) {
  const auto& p = n.as<Conv1dP>();
  return 2.0 * double(p.items * p.T.at(frames)) * double(p.Cin * p.Cout * p.Kw);
}
std::string conv1d_label(const Node& n) {
  const auto& p = n.as<Conv1dP>();
  return "Cin=" + std::to_string(p.Cin) + " Cout=" + std::to_string(p.Cout) +
         " Kw=" + std::to_string(p.Kw);
}
void conv1d_compile(Graph& g, const CompileOptions& opt, Node& n, NodeKernels& kn) {
  const auto& p = n.as<Conv1dP>();
  k::Conv1dDesc d;
  d.B = p.items;
  d.max_T = g.at(p.T);
  d.Cin = p.Cin;
  d.Cout = p.Cout;
  d.Kw = p.Kw;
  d.dil = p.dil;
  d.act = p.act;
  d.residual = p.residual >= 0;
  d.wtype = opt.wtype;
  if (opt.packs && cacheable(g, p.W, p.bias))
    kn.conv = std::make_unique<k::Conv1d>(d, opt.packs->conv1d(d, p.W, p.bias));
  else
    kn.conv = std::make_unique<k::Conv1d>(d, p.W, p.bias);
  if (size_t f = kn.conv->scratch_floats()) n.scratch = g.workspace(n.name + ".im2col", int64_t(f));
}
void conv1d_run(const Exec& e, const Node& n, NodeKernels& kn) {
  Args a(e, n);
  const auto& p = n.as<Conv1dP>();
  if (kn.in_bf16 || kn.out_bf16)  // Kw = 1 (Program::handoff_bf16): its product directly
    return run_product(*kn.conv->pointwise(), kn, a.in(0), a.y, a.yo.rows,
                       p.residual >= 0 ? e.ptr(p.residual) : nullptr);
  kn.conv->run(a.in(0), a.y, p.T.at(e.frames), n.scratch >= 0 ? e.ptr(n.scratch) : nullptr,
               p.residual >= 0 ? e.ptr(p.residual) : nullptr);
}

Shape dwconv_shape(const Graph& g, const std::vector<TId>& in, DwConvP& p, const std::string&) {
  g.check_dim(p.N, "dwconv: N");
  require(T(g, in, 0).sym_rows == p.items * p.N, "dwconv: rows must be items x N");
  return same_as(T(g, in, 0));
}
void dwconv_run(const Exec& e, const Node& n, NodeKernels&) {
  Args a(e, n);
  const auto& p = n.as<DwConvP>();
  k::dwconv_causal(a.in(0), a.ld(0), a.y, a.yo.ld, p.items, p.N.at(e.frames), a.yo.cols, p.W, p.Kw,
                   p.bias, p.silu, p.reverse);
}

// ---------------------------------------------------------------- RWKV
Shape token_shift_shape(const Graph& g, const std::vector<TId>& in, TokenShiftP& p,
                        const std::string&) {
  g.check_dim(p.N, "token_shift: N");
  require(T(g, in, 0).sym_rows == p.items * p.N, "token_shift: rows must be items x N");
  return same_as(T(g, in, 0));
}
void token_shift_run(const Exec& e, const Node& n, NodeKernels&) {
  Args a(e, n);
  const auto& p = n.as<TokenShiftP>();
  k::token_shift(a.in(0), a.ld(0), a.y, a.yo.ld, p.items, p.N.at(e.frames), a.yo.cols, p.hs,
                 p.shift);
}

Shape wkv6_shape(const Graph& g, const std::vector<TId>& in, Wkv6P& p, const std::string&) {
  g.check_dim(p.N, "wkv6: N");
  require(T(g, in, 0).sym_rows == p.items * p.N, "wkv6: rows must be items x N");
  return same_as(T(g, in, 0));
}
void wkv6_run(const Exec& e, const Node& n, NodeKernels&) {
  Args a(e, n);
  const auto& p = n.as<Wkv6P>();
  k::wkv6(a.in(0), a.ld(0), a.in(1), a.ld(1), a.in(2), a.ld(2), a.in(3), a.ld(3), p.u, a.y, a.yo.ld,
          p.items, p.N.at(e.frames), a.yo.cols, p.hs, p.bidirectional);
}

// ---------------------------------------------------------------- Mamba
Shape scan_shape(const Graph& g, const std::vector<TId>& in, ScanP& p, const std::string&) {
  g.check_dim(p.N, "scan: N");
  require(T(g, in, 0).sym_rows == p.items * p.N, "scan: rows must be items x N");
  p.accumulate = in.size() == 6;
  return same_as(T(g, in, 0));
}
void scan_run(const Exec& e, const Node& n, NodeKernels&) {
  Args a(e, n);
  const auto& p = n.as<ScanP>();
  k::ScanDesc d;
  d.B = p.items;
  d.N = p.N.at(e.frames);
  d.d_inner = a.yo.cols;
  d.d_state = a.t(2).cols;
  d.ldu = a.ld(0);
  d.lddelta = a.ld(1);
  d.ldB = a.ld(2);
  d.ldC = a.ld(3);
  d.ldz = a.ld(4);
  d.ldy = a.yo.ld;
  d.reverse = p.reverse;
  d.accumulate = p.accumulate;
  if (p.accumulate && a.y != a.in(5))
    copy_rows(a.in(5), a.ld(5), a.y, a.yo.ld, a.yo.rows, a.yo.cols);
  k::selective_scan(d, a.in(0), a.in(1), p.dt_bias, p.A, a.in(2), a.in(3), p.D, a.in(4), a.y);
}

// ---------------------------------------------------------------- rows by index
Shape gather_shape(const Graph&, const std::vector<TId>&, GatherP& p, const std::string&) {
  require(p.cols > 0 && p.table_rows > 0, "gather: empty table");
  return {p.rows, p.cols};
}
void gather_run(const Exec& e, const Node& n, NodeKernels&) {
  Args a(e, n);
  const auto& p = n.as<GatherP>();
  const int32_t* ids = e.slot(IntSlot::ids);
  for (int64_t r = 0; r < a.yo.rows; ++r)
    std::memcpy(a.y + r * a.yo.ld, p.table + int64_t(ids[r]) * p.cols, sizeof(float) * p.cols);
}

Shape pick_rows_shape(const Graph& g, const std::vector<TId>& in, PickRowsP& p,
                      const std::string&) {
  g.check_dim(p.N, "pick_rows: N");
  require(T(g, in, 0).sym_rows == p.items * p.N, "pick_rows: rows must be items x N");
  return {p.items, T(g, in, 0).cols};
}
void pick_rows_run(const Exec& e, const Node& n, NodeKernels&) {
  Args a(e, n);
  const auto& p = n.as<PickRowsP>();
  const int32_t* idx = e.slot(IntSlot::pick);
  const int64_t N = p.N.at(e.frames);
  for (int64_t b = 0; b < p.items; ++b)
    std::memcpy(a.y + b * a.yo.ld, a.in(0) + (b * N + idx[b]) * a.ld(0), sizeof(float) * a.yo.cols);
}

Shape copy_shape(const Graph& g, const std::vector<TId>& in, CopyP&, const std::string&) {
  return same_as(T(g, in, 0));
}
void copy_run(const Exec& e, const Node& n, NodeKernels&) {
  Args a(e, n);
  copy_rows(a.in(0), a.ld(0), a.y, a.yo.ld, a.yo.rows, a.yo.cols);
}

// ---------------------------------------------------------------- the table
// One entry from an op's functions: the shape rule reads the op's own parameter struct.
template <class P, Shape (*S)(const Graph&, const std::vector<TId>&, P&, const std::string&)>
Shape shape_of(const Graph& g, const std::vector<TId>& in, OpParams& p, const std::string& nm) {
  return S(g, in, std::get<P>(p), nm);
}

template <class P, Shape (*S)(const Graph&, const std::vector<TId>&, P&, const std::string&)>
constexpr OpInfo entry(const char* name, size_t inputs_min, size_t inputs_max,
                       void (*run)(const Exec&, const Node&, NodeKernels&),
                       double (*flops)(const Graph&, const Node&, int64_t) = no_flops,
                       std::string (*label)(const Node&) = no_label,
                       void (*compile)(Graph&, const CompileOptions&, Node&,
                                       NodeKernels&) = no_compile) {
  static_assert(std::is_same_v<std::variant_alternative_t<size_t(P::kOp), OpParams>, P>,
                "OpParams must list the parameter structs in the order of Op");
  return OpInfo{P::kOp, name, inputs_min, inputs_max, shape_of<P, S>, flops, label, compile, run};
}

constexpr OpInfo kOps[] = {
    entry<MatmulP, matmul_shape>("matmul", 1, 2, matmul_run, matmul_flops, matmul_label,
                                 matmul_compile),
    entry<AddRowP, add_row_shape>("add_row", 1, 1, add_row_run),
    entry<ActP, act_shape>("act", 1, 1, act_run),
    entry<AddP, add_shape>("add", 2, 2, add_run),
    entry<LayerNormP, layernorm_shape>("layernorm", 1, 1, layernorm_run),
    entry<ModulateP, modulate_shape>("modulate", 2, 2, modulate_run),
    entry<AdaLnP, adaln_shape>("adaln", 2, 2, adaln_run),
    entry<GroupNormP, groupnorm_shape>("groupnorm", 1, 1, groupnorm_run),
    entry<MulActP, mul_act_shape>("mul_act", 2, 2, mul_act_run),
    entry<MulColP, mul_col_shape>("mul_col", 2, 2, mul_col_run),
    entry<AttentionP, attention_shape>("attention", 3, 3, attention_run, attention_flops,
                                       attention_label),
    entry<InterleaveP, interleave_shape>("interleave", 2, 2, interleave_run),
    entry<SplitSumP, split_sum_shape>("split_sum", 1, 1, split_sum_run),
    entry<SplitSumInterleaveP, split_sum_interleave_shape>("split_sum_interleave", 1, 1,
                                                           split_sum_interleave_run),
    entry<ZeroPaddedP, zero_padded_shape>("zero_padded", 1, 8, zero_padded_run),
    entry<Conv1dP, conv1d_shape>("conv1d", 1, 2, conv1d_run, conv1d_flops, conv1d_label,
                                 conv1d_compile),
    entry<DwConvP, dwconv_shape>("dwconv", 1, 1, dwconv_run),
    entry<TokenShiftP, token_shift_shape>("token_shift", 1, 1, token_shift_run),
    entry<Wkv6P, wkv6_shape>("wkv6", 4, 4, wkv6_run),
    entry<ScanP, scan_shape>("scan", 5, 6, scan_run),
    entry<GatherP, gather_shape>("gather", 0, 0, gather_run),
    entry<PickRowsP, pick_rows_shape>("pick_rows", 1, 1, pick_rows_run),
    entry<CopyP, copy_shape>("copy", 1, 1, copy_run),
};
constexpr size_t kNumOps = sizeof(kOps) / sizeof(kOps[0]);
static_assert(kNumOps == std::variant_size_v<OpParams>, "one table entry per op");

constexpr bool table_in_order() {
  for (size_t i = 0; i < kNumOps; ++i)
    if (size_t(kOps[i].op) != i) return false;
  return true;
}
static_assert(table_in_order(), "the op table must list the ops in the order of Op");

}  // namespace

const OpInfo& op_info(Op op) { return kOps[size_t(op) < kNumOps ? size_t(op) : 0]; }

const char* op_name(Op op) { return size_t(op) < kNumOps ? kOps[size_t(op)].name : "?"; }

float* Exec::ptr(TId id) const { return tensor_storage(ts, arena, id); }

const int32_t* Exec::slot(IntSlot s) const {
  const auto& v = ints[size_t(s)];
  return v.empty() ? nullptr : v.data();
}

float* tensor_storage(const std::vector<Tensor>& ts, float* arena, TId id) {
  const Tensor& t = ts[size_t(id)];
  switch (t.kind) {
    case Kind::weight:
      return const_cast<float*>(t.wptr);
    case Kind::view: {
      const Tensor& r = ts[size_t(t.base)];
      float* b = r.kind == Kind::weight ? const_cast<float*>(r.wptr) : arena + r.offset;
      return b + t.row_off * t.ld + t.col_off;
    }
    default:
      if (t.offset < 0) throw Error("graph: tensor '" + t.name + "' has no storage (unused)");
      return arena + t.offset;
  }
}

}  // namespace tmo::g
