// Graph builder: tensors, views and the builder methods of the ops (their shape rules,
// FLOPs and executors are the op table, graph/ops.cpp).
#include "graph/graph.h"

#include "graph/ops_impl.h"

#include <tuple>

#include "kernels/error.h"

namespace tmo::g {

static void require(bool ok, const std::string& what) {
  if (!ok) throw Error("graph: " + what);
}

std::string Dim::str() const {
  if (!per_t) return std::to_string(c);
  std::string s = (per_t == 1 ? "" : std::to_string(per_t)) + "T";
  if (c > 0) s += "+" + std::to_string(c);
  if (c < 0) s += std::to_string(c);
  return s;
}

Graph::Graph(int64_t max_frames) : max_frames_(max_frames) {
  require(max_frames >= 1, "max_frames must be at least 1");
}

int64_t Graph::at(Dim d) const {
  require(!d.depends_on_t() || max_frames_ > 0,
          "size " + d.str() + " depends on T in a graph built without max_frames");
  return d.at(max_frames_);
}

void Graph::check_dim(Dim d, const std::string& what) const {
  require(at(d) > 0 && (!d.depends_on_t() || (d.per_t > 0 && d.at(1) > 0)),
          what + " (" + d.str() + ") must be positive for every T and not shrink as T grows");
}

TId Graph::new_tensor(const std::string& name, Dim rows, int64_t cols) {
  require(cols > 0, "tensor '" + name + "' has an empty shape");
  check_dim(rows, "rows of tensor '" + name + "'");
  Tensor t;
  t.name = name;
  t.sym_rows = rows;
  t.rows = at(rows);
  t.cols = cols;
  t.ld = cols;
  tensors_.push_back(t);
  return TId(tensors_.size() - 1);
}

TId Graph::input(const std::string& name, Dim rows, int64_t cols) {
  TId t = new_tensor(name, rows, cols);
  tensors_[t].kind = Kind::input;
  return t;
}

TId Graph::weight(const std::string& name, const float* p, int64_t rows, int64_t cols) {
  TId t = new_tensor(name, rows, cols);
  tensors_[t].kind = Kind::weight;
  tensors_[t].wptr = p;
  return t;
}

bool Graph::owns(const float* p) const {
  for (const auto& c : consts_)
    if (!c->empty() && p >= c->data() && p < c->data() + c->size()) return true;
  return false;
}

const float* Graph::own(std::vector<float> data) {
  consts_.push_back(std::make_shared<std::vector<float>>(std::move(data)));
  return consts_.back()->data();
}

TId Graph::constant(const std::string& name, std::vector<float> data, int64_t rows, int64_t cols) {
  require(int64_t(data.size()) == rows * cols, "constant '" + name + "' size mismatch");
  const float* p = own(std::move(data));
  TId t = weight(name, p, rows, cols);
  tensors_[t].owned_const = int(consts_.size() - 1);
  return t;
}

TId Graph::view(TId base, Dim row_off, Dim rows, int64_t col_off, int64_t cols) {
  const Tensor b = tensors_[base];  // a copy: new_tensor() may reallocate tensors_
  const std::string nm = b.name + "[" + row_off.str() + ":" + (row_off + rows).str() + "," +
                         std::to_string(col_off) + ":" + std::to_string(col_off + cols) + "]";
  check_dim(rows, "rows of view " + nm);
  // in range at T = 1 and T = max (affine in T: then at every T in between)
  auto fits = [&](int64_t T) {
    return row_off.at(T) >= 0 && row_off.at(T) + rows.at(T) <= b.sym_rows.at(T);
  };
  require(col_off >= 0 && cols > 0 && col_off + cols <= b.cols && fits(max_frames_) &&
              (!(row_off.depends_on_t() || rows.depends_on_t() || b.sym_rows.depends_on_t()) ||
               fits(1)),
          "view of '" + b.name + "' out of range");
  require(b.kind != Kind::weight || !(row_off.depends_on_t() || b.sym_row_off.depends_on_t()),
          "view of weight '" + b.name + "' at a T-dependent row");
  Tensor t;
  t.name = nm;
  t.kind = b.kind == Kind::weight ? Kind::weight : Kind::view;
  t.sym_rows = rows;
  t.rows = at(rows);
  t.cols = cols;
  t.ld = b.ld;
  // views of views collapse onto the root
  t.base = b.kind == Kind::view ? b.base : base;
  t.sym_row_off = row_off + (b.kind == Kind::view ? b.sym_row_off : Dim());
  t.row_off = at(t.sym_row_off);
  t.col_off = col_off + (b.kind == Kind::view ? b.col_off : 0);
  if (b.kind == Kind::weight) {
    t.base = -1;
    t.wptr = b.wptr + at(row_off) * b.ld + col_off;
  }
  tensors_.push_back(t);
  return TId(tensors_.size() - 1);
}

void Graph::mark_output(TId t) {
  TId root = tensors_[t].kind == Kind::view ? tensors_[t].base : t;
  tensors_[root].is_output = true;
  tensors_[t].is_output = true;
}

TId Graph::workspace(const std::string& name, int64_t floats) {
  return new_tensor(name, 1, floats);
}

// ---------------------------------------------------------------- ops
TId Graph::add_op(std::vector<TId> in, OpParams p, const std::string& name) {
  const OpInfo& info = op_info(Op(p.index()));
  const std::string nm = name.empty() ? info.name : name;
  require(in.size() >= info.inputs_min && in.size() <= info.inputs_max,
          nm + ": " + std::to_string(in.size()) + " inputs for " + info.name);
  for (TId t : in)
    require(t >= 0 && size_t(t) < tensors_.size(), nm + ": input is not a tensor of this graph");
  const Shape s = info.shape(*this, in, p, nm);
  const TId y = new_tensor(nm, s.rows, s.cols);
  Node n;
  n.in = std::move(in);
  n.out = y;
  n.name = nm;
  n.p = p;
  nodes_.push_back(std::move(n));
  return y;
}

// Linear: matmul, add_row, act and add nodes; the fusion pass folds them into one epilogue.
TId Graph::linear(TId x, const float* W, int64_t N, const float* bias, k::Act a, TId residual,
                  const std::string& name) {
  const std::string nm = name.empty() ? "linear" : name;
  MatmulP mp;
  mp.W = W;
  mp.N = N;
  TId cur = add_op({x}, mp, nm);
  if (bias) cur = add_op({cur}, AddRowP{bias}, nm + ".bias");
  if (a != k::Act::none) cur = act(cur, a, nm + ".act");
  if (residual >= 0) {
    require(tensors_[residual].sym_rows == tensors_[x].sym_rows && tensors_[residual].cols == N,
            nm + ": residual shape mismatch");
    cur = add(cur, residual, 1, 1, nm + ".residual");
  }
  return cur;
}

TId Graph::act(TId x, k::Act a, const std::string& name) { return add_op({x}, ActP{a}, name); }

TId Graph::add(TId a, TId b, float alpha, float beta, const std::string& name) {
  return add_op({a, b}, AddP{alpha, beta}, name);
}

TId Graph::layernorm(TId x, const float* gamma, const float* beta, float eps,
                     const std::string& name) {
  return add_op({x}, LayerNormP{gamma, beta, eps}, name);
}

// AdaLN: layernorm (no affine) and modulate (and silu) nodes, fused into one adaln.
TId Graph::adaln(TId x, TId ss, Dim rows_per_item, float eps, bool silu, const std::string& name,
                 int64_t repeat) {
  const std::string nm = name.empty() ? "adaln" : name;
  check_dim(rows_per_item, nm + ": rows_per_item");
  TId ln = layernorm(x, nullptr, nullptr, eps, nm + ".ln");
  TId y = add_op({ln, ss}, ModulateP{rows_per_item, repeat}, nm);
  return silu ? act(y, k::Act::silu, nm + ".silu") : y;
}

TId Graph::groupnorm(TId x, int64_t groups, const float* gamma, const float* beta, float eps,
                     const std::string& name) {
  return add_op({x}, GroupNormP{groups, gamma, beta, eps}, name);
}

TId Graph::mul_act(TId x, TId gate, k::Act a, const std::string& name) {
  return add_op({x, gate}, MulActP{a}, name);
}

TId Graph::mul_col(TId a, TId b, const float* v, const std::string& name) {
  return add_op({a, b}, MulColP{v}, name);
}

TId Graph::attention(TId q, TId k, TId v, const k::AttnDesc& d, IntSlot kv_valid,
                     const std::string& name) {
  AttentionP p;
  p.d = d;
  p.kv_valid = kv_valid;
  return add_op({q, k, v}, p, name);
}

TId Graph::interleave(TId a, TId b, int64_t B, Dim T, const std::string& name) {
  return add_op({a, b}, InterleaveP{{B, T, 0}}, name);
}

TId Graph::split_sum(TId X, int64_t B, Dim T, const std::string& name) {
  return add_op({X}, SplitSumP{{B, T, 0}}, name);
}

TId Graph::zero_padded(TId x, int64_t items, Dim T, IntSlot valid, const std::string& name,
                       int64_t repeat) {
  return add_op({x}, ZeroPaddedP{{items, T, valid, repeat}}, name);
}

TId Graph::zero_padded(const std::vector<TId>& xs, int64_t items, Dim T, IntSlot valid,
                       const std::string& name) {
  return add_op(xs, ZeroPaddedP{{items, T, valid, int64_t(xs.size())}}, name);
}

TId Graph::conv1d(TId x, int64_t items, Dim T, const float* W, int64_t Cout, int64_t Kw,
                  int64_t dil, const float* bias, k::Act a, TId residual, const std::string& name) {
  const Conv1dP p{items, T, W, bias, 0, Cout, Kw, dil, a, residual};  // Cin: the shape rule
  return add_op(residual >= 0 ? std::vector<TId>{x, residual} : std::vector<TId>{x}, p,
                name.empty() ? "conv1d" : name);
}

TId Graph::dwconv(TId x, int64_t items, Dim N, const float* W, int64_t Kw, const float* bias,
                  bool silu, bool reverse, const std::string& name) {
  return add_op({x}, DwConvP{items, N, W, Kw, bias, silu, reverse}, name);
}

TId Graph::token_shift(TId x, int64_t items, Dim N, int64_t hs, int64_t d,
                       const std::string& name) {
  return add_op({x}, TokenShiftP{items, N, hs, d}, name);
}

TId Graph::wkv6(TId r, TId kk, TId v, TId w, const float* u, int64_t items, Dim N, int64_t hs,
                bool bidirectional, const std::string& name) {
  return add_op({r, kk, v, w}, Wkv6P{u, items, N, hs, bidirectional}, name);
}

TId Graph::scan(TId u, TId delta, TId Bm, TId Cm, TId z, const float* dt_bias, const float* A,
                const float* D, int64_t items, Dim N, bool reverse, TId accumulate_into,
                const std::string& name) {
  std::vector<TId> in{u, delta, Bm, Cm, z};
  if (accumulate_into >= 0) in.push_back(accumulate_into);
  return add_op(std::move(in), ScanP{dt_bias, A, D, items, N, reverse, false}, name);
}

TId Graph::gather(const float* table, int64_t table_rows, int64_t cols, Dim rows,
                  const std::string& name) {
  return add_op({}, GatherP{table, table_rows, cols, rows}, name);
}

TId Graph::pick_rows(TId x, int64_t items, Dim N, const std::string& name) {
  return add_op({x}, PickRowsP{items, N}, name);
}

TId Graph::copy(TId x, const std::string& name) { return add_op({x}, CopyP{}, name); }

}  // namespace tmo::g

namespace tmo::g {

bool PackCache::Key::operator<(const Key& o) const {
  return std::tie(W, bias, K, N, kw, layout) < std::tie(o.W, o.bias, o.K, o.N, o.kw, o.layout);
}

std::shared_ptr<const k::PackedWeights> PackCache::get(
    const Key& key, const std::function<std::shared_ptr<const k::PackedWeights>()>& make) {
  // Packing under the lock: two contexts preparing at once pack each weight once, in turn.
  std::lock_guard<std::mutex> lock(mu_);
  auto it = map_.find(key);
  if (it != map_.end()) {
    ++hits_;
    return it->second;
  }
  auto p = make();
  bytes_ += k::packed_bytes(*p);
  map_.emplace(key, p);
  return p;
}

std::shared_ptr<const k::PackedWeights> PackCache::matmul(const float* W, const float* bias,
                                                          int64_t K, int64_t N, k::WType wtype) {
  return get(Key{W, bias, K, N, 0, k::pack_layout(wtype)},
             [&] { return k::pack_weights(K, N, wtype, W, bias); });
}

std::shared_ptr<const k::PackedWeights> PackCache::conv1d(const k::Conv1dDesc& d, const float* W,
                                                          const float* bias) {
  return get(Key{W, bias, d.Kw * d.Cin, d.Cout, d.Kw, k::pack_layout(d.wtype)},
             [&] { return k::Conv1d::pack(d, W, bias); });
}

size_t PackCache::bytes() const {
  std::lock_guard<std::mutex> lock(mu_);
  return bytes_;
}
size_t PackCache::entries() const {
  std::lock_guard<std::mutex> lock(mu_);
  return map_.size();
}
size_t PackCache::hits() const {
  std::lock_guard<std::mutex> lock(mu_);
  return hits_;
}

}  // namespace tmo::g
