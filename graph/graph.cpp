// Graph builder: shape rules of every op. (Executor: program.cpp.)
#include "graph/graph.h"

#include "kernels/error.h"

namespace tmo::g {

const char* op_name(Op op) {
  switch (op) {
    case Op::matmul:
      return "matmul";
    case Op::add_row:
      return "add_row";
    case Op::act:
      return "act";
    case Op::add:
      return "add";
    case Op::layernorm:
      return "layernorm";
    case Op::modulate:
      return "modulate";
    case Op::adaln:
      return "adaln";
    case Op::groupnorm:
      return "groupnorm";
    case Op::mul_act:
      return "mul_act";
    case Op::mul_col:
      return "mul_col";
    case Op::attention:
      return "attention";
    case Op::interleave:
      return "interleave";
    case Op::split_sum:
      return "split_sum";
    case Op::split_sum_interleave:
      return "split_sum_interleave";
    case Op::zero_padded:
      return "zero_padded";
    case Op::conv1d:
      return "conv1d";
    case Op::dwconv:
      return "dwconv";
    case Op::token_shift:
      return "token_shift";
    case Op::wkv6:
      return "wkv6";
    case Op::scan:
      return "scan";
    case Op::gather:
      return "gather";
    case Op::pick_rows:
      return "pick_rows";
    case Op::copy:
      return "copy";
  }
  return "?";
}

static void require(bool ok, const std::string& what) {
  if (!ok) throw Error("graph: " + what);
}

TId Graph::new_tensor(const std::string& name, int64_t rows, int64_t cols) {
  require(rows > 0 && cols > 0, "tensor '" + name + "' has an empty shape");
  Tensor t;
  t.name = name;
  t.rows = rows;
  t.cols = cols;
  t.ld = cols;
  tensors_.push_back(t);
  return TId(tensors_.size() - 1);
}

Node& Graph::add_node(Op op, std::vector<TId> in, TId out, const std::string& name) {
  Node n;
  n.op = op;
  n.in = std::move(in);
  n.out = out;
  n.name = name.empty() ? tensors_[out].name : name;
  nodes_.push_back(std::move(n));
  return nodes_.back();
}

TId Graph::input(const std::string& name, int64_t rows, int64_t cols) {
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

TId Graph::view(TId base, int64_t row_off, int64_t rows, int64_t col_off, int64_t cols) {
  const Tensor b = tensors_[base];  // a copy: new_tensor() may reallocate tensors_
  require(row_off >= 0 && col_off >= 0 && row_off + rows <= b.rows && col_off + cols <= b.cols,
          "view of '" + b.name + "' out of range");
  Tensor t;
  t.name = b.name + "[" + std::to_string(row_off) + ":" + std::to_string(row_off + rows) + "," +
           std::to_string(col_off) + ":" + std::to_string(col_off + cols) + "]";
  t.kind = b.kind == Kind::weight ? Kind::weight : Kind::view;
  t.rows = rows;
  t.cols = cols;
  t.ld = b.ld;
  // views of views collapse onto the root
  t.base = b.kind == Kind::view ? b.base : base;
  t.row_off = row_off + (b.kind == Kind::view ? b.row_off : 0);
  t.col_off = col_off + (b.kind == Kind::view ? b.col_off : 0);
  if (b.kind == Kind::weight) {
    t.base = -1;
    t.wptr = b.wptr + row_off * b.ld + col_off;
  }
  tensors_.push_back(t);
  return TId(tensors_.size() - 1);
}

void Graph::mark_output(TId t) {
  TId root = tensors_[t].kind == Kind::view ? tensors_[t].base : t;
  tensors_[root].is_output = true;
  tensors_[t].is_output = true;
}

// ---------------------------------------------------------------- ops

TId Graph::linear(TId x, const float* W, int64_t N, const float* bias, k::Act a, TId residual,
                  const std::string& name) {
  const Tensor xt = tensors_[x];  // a copy: new_tensor() may reallocate tensors_
  std::string nm = name.empty() ? "linear" : name;
  TId y = new_tensor(nm, xt.rows, N);
  Node& n = add_node(Op::matmul, {x}, y, nm);
  n.w = W;
  n.wN = N;
  n.wK = xt.cols;
  TId cur = y;
  if (bias) {
    TId b = new_tensor(nm + ".bias", xt.rows, N);
    Node& nb = add_node(Op::add_row, {cur}, b, nm + ".bias");
    nb.w = bias;
    cur = b;
  }
  if (a != k::Act::none) cur = act(cur, a, nm + ".act");
  if (residual >= 0) {
    require(tensors_[residual].rows == xt.rows && tensors_[residual].cols == N,
            nm + ": residual shape mismatch");
    cur = add(cur, residual, 1, 1, nm + ".residual");
  }
  return cur;
}

TId Graph::act(TId x, k::Act a, const std::string& name) {
  TId y = new_tensor(name.empty() ? "act" : name, tensors_[x].rows, tensors_[x].cols);
  add_node(Op::act, {x}, y, name).act = a;
  return y;
}

TId Graph::add(TId a, TId b, float alpha, float beta, const std::string& name) {
  require(tensors_[a].rows == tensors_[b].rows && tensors_[a].cols == tensors_[b].cols,
          "add: shapes differ (" + tensors_[a].name + ", " + tensors_[b].name + ")");
  TId y = new_tensor(name.empty() ? "add" : name, tensors_[a].rows, tensors_[a].cols);
  Node& n = add_node(Op::add, {a, b}, y, name);
  n.alpha = alpha;
  n.beta = beta;
  return y;
}

TId Graph::layernorm(TId x, const float* gamma, const float* beta, float eps,
                     const std::string& name) {
  TId y = new_tensor(name.empty() ? "layernorm" : name, tensors_[x].rows, tensors_[x].cols);
  Node& n = add_node(Op::layernorm, {x}, y, name);
  n.w = gamma;
  n.w2 = beta;
  n.eps = eps;
  return y;
}

TId Graph::adaln(TId x, TId ss, int64_t rows_per_item, float eps, bool silu,
                 const std::string& name) {
  const Tensor xt = tensors_[x];  // a copy: new_tensor() may reallocate tensors_
  std::string nm = name.empty() ? "adaln" : name;
  require(xt.rows % rows_per_item == 0, nm + ": rows not a multiple of rows_per_item");
  require(tensors_[ss].rows == xt.rows / rows_per_item && tensors_[ss].cols == 2 * xt.cols,
          nm + ": scale/shift must be (items, 2C)");
  TId ln = layernorm(x, nullptr, nullptr, eps, nm + ".ln");
  TId y = new_tensor(nm, xt.rows, xt.cols);
  Node& n = add_node(Op::modulate, {ln, ss}, y, nm);
  n.n = rows_per_item;
  n.eps = eps;
  if (silu) return act(y, k::Act::silu, nm + ".silu");
  return y;
}

TId Graph::groupnorm(TId x, int64_t groups, const float* gamma, const float* beta, float eps,
                     const std::string& name) {
  require(tensors_[x].cols % groups == 0, "groupnorm: channels not a multiple of groups");
  TId y = new_tensor(name.empty() ? "groupnorm" : name, tensors_[x].rows, tensors_[x].cols);
  Node& n = add_node(Op::groupnorm, {x}, y, name);
  n.groups = groups;
  n.w = gamma;
  n.w2 = beta;
  n.eps = eps;
  return y;
}

TId Graph::mul_act(TId x, TId gate, k::Act a, const std::string& name) {
  require(tensors_[x].rows == tensors_[gate].rows && tensors_[x].cols == tensors_[gate].cols,
          "mul_act: shapes differ");
  TId y = new_tensor(name.empty() ? "mul_act" : name, tensors_[x].rows, tensors_[x].cols);
  add_node(Op::mul_act, {x, gate}, y, name).act = a;
  return y;
}

TId Graph::mul_col(TId a, TId b, const float* v, const std::string& name) {
  require(tensors_[a].rows == tensors_[b].rows && tensors_[a].cols == tensors_[b].cols,
          "mul_col: shapes differ");
  TId y = new_tensor(name.empty() ? "mul_col" : name, tensors_[a].rows, tensors_[a].cols);
  add_node(Op::mul_col, {a, b}, y, name).w = v;
  return y;
}

TId Graph::attention(TId q, TId k, TId v, const k::AttnDesc& d, IntSlot kv_valid,
                     const std::string& name) {
  require(tensors_[q].rows == d.B * d.Nq && tensors_[k].rows == d.B * d.Nk &&
              tensors_[v].rows == d.B * d.Nk,
          "attention: rows do not match items x length");
  require(tensors_[q].cols == d.H * d.dh && tensors_[k].cols == d.H * d.dh &&
              tensors_[v].cols == d.H * d.dh,
          "attention: cols must be heads x head size");
  TId y = new_tensor(name.empty() ? "attention" : name, d.B * d.Nq, d.H * d.dh);
  Node& n = add_node(Op::attention, {q, k, v}, y, name);
  n.attn = d;
  n.slot = kv_valid;
  return y;
}

TId Graph::interleave(TId a, TId b, int64_t B, int64_t T, const std::string& name) {
  const Tensor at = tensors_[a];  // a copy: new_tensor() may reallocate tensors_
  require(at.rows == B * T && tensors_[b].rows == B * T && tensors_[b].cols == at.cols,
          "interleave: a, b must be (B*T, C)");
  TId y = new_tensor(name.empty() ? "interleave" : name, 2 * B * T, 2 * at.cols);
  Node& n = add_node(Op::interleave, {a, b}, y, name);
  n.items = B;
  n.n = T;
  n.c = at.cols;
  return y;
}

TId Graph::split_sum(TId X, int64_t B, int64_t T, const std::string& name) {
  const Tensor xt = tensors_[X];  // a copy: new_tensor() may reallocate tensors_
  require(xt.rows == 2 * B * T && xt.cols % 2 == 0, "split_sum: X must be (B*2T, 2C)");
  TId y = new_tensor(name.empty() ? "split_sum" : name, 2 * B * T, xt.cols / 2);
  Node& n = add_node(Op::split_sum, {X}, y, name);
  n.items = B;
  n.n = T;
  n.c = xt.cols / 2;
  return y;
}

TId Graph::zero_padded(TId x, int64_t items, int64_t T, IntSlot valid, const std::string& name) {
  require(tensors_[x].rows == items * T, "zero_padded: rows must be items x T");
  TId y = new_tensor(name.empty() ? "zero_padded" : name, tensors_[x].rows, tensors_[x].cols);
  Node& n = add_node(Op::zero_padded, {x}, y, name);
  n.items = items;
  n.n = T;
  n.slot = valid;
  return y;
}

TId Graph::conv1d(TId x, int64_t items, int64_t T, const float* W, int64_t Cout, int64_t Kw,
                  int64_t dil, const float* bias, k::Act a, TId residual, const std::string& name) {
  require(tensors_[x].rows == items * T, "conv1d: rows must be items x T");
  std::string nm = name.empty() ? "conv1d" : name;
  TId y = new_tensor(nm, items * T, Cout);
  Node& n = add_node(Op::conv1d,
                     residual >= 0 ? std::vector<TId>{x, residual} : std::vector<TId>{x}, y, nm);
  n.items = items;
  n.n = T;
  n.w = W;
  n.w2 = bias;
  n.wN = Cout;
  n.wK = tensors_[x].cols;
  n.kw = Kw;
  n.dil = dil;
  n.act = a;
  n.residual = residual;
  return y;
}

TId Graph::dwconv(TId x, int64_t items, int64_t N, const float* W, int64_t Kw, const float* bias,
                  bool silu, bool reverse, const std::string& name) {
  require(tensors_[x].rows == items * N, "dwconv: rows must be items x N");
  TId y = new_tensor(name.empty() ? "dwconv" : name, tensors_[x].rows, tensors_[x].cols);
  Node& n = add_node(Op::dwconv, {x}, y, name);
  n.items = items;
  n.n = N;
  n.w = W;
  n.w2 = bias;
  n.kw = Kw;
  n.flag = silu;
  n.rev = reverse;
  return y;
}

TId Graph::token_shift(TId x, int64_t items, int64_t N, int64_t hs, int64_t d,
                       const std::string& name) {
  require(tensors_[x].rows == items * N, "token_shift: rows must be items x N");
  TId y = new_tensor(name.empty() ? "token_shift" : name, tensors_[x].rows, tensors_[x].cols);
  Node& n = add_node(Op::token_shift, {x}, y, name);
  n.items = items;
  n.n = N;
  n.hs = hs;
  n.shift = d;
  return y;
}

TId Graph::wkv6(TId r, TId kk, TId v, TId w, const float* u, int64_t items, int64_t N, int64_t hs,
                bool bidirectional, const std::string& name) {
  require(tensors_[r].rows == items * N, "wkv6: rows must be items x N");
  TId y = new_tensor(name.empty() ? "wkv6" : name, tensors_[r].rows, tensors_[r].cols);
  Node& n = add_node(Op::wkv6, {r, kk, v, w}, y, name);
  n.items = items;
  n.n = N;
  n.hs = hs;
  n.w = u;
  n.flag = bidirectional;
  return y;
}

TId Graph::scan(TId u, TId delta, TId Bm, TId Cm, TId z, const float* dt_bias, const float* A,
                const float* D, int64_t items, int64_t N, bool reverse, TId accumulate_into,
                const std::string& name) {
  require(tensors_[u].rows == items * N, "scan: rows must be items x N");
  TId y = new_tensor(name.empty() ? "scan" : name, tensors_[u].rows, tensors_[u].cols);
  std::vector<TId> in{u, delta, Bm, Cm, z};
  if (accumulate_into >= 0) in.push_back(accumulate_into);
  Node& n = add_node(Op::scan, in, y, name);
  n.items = items;
  n.n = N;
  n.w = dt_bias;
  n.w2 = A;
  n.w3 = D;
  n.rev = reverse;
  n.flag = accumulate_into >= 0;
  n.residual = accumulate_into;
  return y;
}

TId Graph::gather(const float* table, int64_t table_rows, int64_t cols, int64_t rows,
                  const std::string& name) {
  TId y = new_tensor(name.empty() ? "gather" : name, rows, cols);
  Node& n = add_node(Op::gather, {}, y, name);
  n.w = table;
  n.wN = table_rows;
  n.c = cols;
  n.slot = IntSlot::ids;
  return y;
}

TId Graph::pick_rows(TId x, int64_t items, int64_t N, const std::string& name) {
  require(tensors_[x].rows == items * N, "pick_rows: rows must be items x N");
  TId y = new_tensor(name.empty() ? "pick_rows" : name, items, tensors_[x].cols);
  Node& n = add_node(Op::pick_rows, {x}, y, name);
  n.items = items;
  n.n = N;
  n.slot = IntSlot::pick;
  return y;
}

TId Graph::copy(TId x, const std::string& name) {
  TId y = new_tensor(name.empty() ? "copy" : name, tensors_[x].rows, tensors_[x].cols);
  add_node(Op::copy, {x}, y, name);
  return y;
}

}  // namespace tmo::g
