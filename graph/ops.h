// The graph's ops: one typed parameter struct per op, and the node that holds one.
//
// An op is an enum value, a parameter struct and one table entry (graph/ops.cpp: shape rule,
// FLOPs, DOT label, kernel creation at compile, executor). std::variant keeps the two in step:
// OpParams lists the structs in the order of Op, each struct names its Op (kOp), and ops.cpp
// checks both at compile time. A node's op is the index of the alternative it holds, so the
// enum and the parameters cannot disagree.
//
// Sizes that follow the frame count T are Dims (graph/dim.h), evaluated by the executor at the
// program's current frame count.
#pragma once
#include <cstdint>
#include <string>
#include <variant>
#include <vector>

#include "graph/dim.h"
#include "kernels/kernels.h"

namespace tmo::g {

using TId = int;

enum class Op : uint8_t {
  matmul,                // y = x W^T (+bias, act, +residual when fused)         [rows, N]
  add_row,               // y = x + v (v a weight vector of cols)
  act,                   // y = act(x)
  add,                   // y = alpha*a + beta*b
  layernorm,             // y = LN(x) (gamma/beta optional)
  modulate,              // y = x * (1 + scale[item]) + shift[item]
  adaln,                 // fused layernorm(no affine) + modulate (+ silu)
  groupnorm,             // per-row GroupNorm, affine
  mul_act,               // y = x * act(g)
  mul_col,               // y = a + b * v[c]   (v a weight vector; RWKV's lerps)
  attention,             // multi-head attention over q, k, v views
  interleave,            // X (B, 2T, 2C) from a, b
  split_sum,             // a', b' from X, written as one (2*B*T, C) tensor: a' rows then b' rows
  split_sum_interleave,  // interleave(split_sum(X)) (made by fusion only)
  zero_padded,           // rows t >= valid of each item set to 0 (in place copy)
  conv1d,                // time convolution, kernel 1 or 3
  dwconv,                // depthwise causal conv (Mamba)
  token_shift,           // RWKV token shift
  wkv6,                  // RWKV-6 WKV
  scan,                  // Mamba selective scan
  gather,                // y[r] = table[ids[r]] (token embedding)
  pick_rows,             // y[b] = x[b * N + idx[b]]
  copy,                  // y = x (strided copy)
};
const char* op_name(Op op);

// Integer arrays the caller sets per run (valid lengths, token ids, row indices).
enum class IntSlot : uint8_t { none, valid, valid2x, valid_rows2, ids, pick };

// ---- parameters, one struct per op (inputs in brackets). Weights are pointers the model
// (or the graph, for its constants) owns; items x N rows are N rows per sequence item.
struct MatmulP {  // [x (+residual once fused)]
  static constexpr Op kOp = Op::matmul;
  const float* W = nullptr;     // (N, K), row-major
  const float* bias = nullptr;  // (N) or null
  int64_t K = 0, N = 0;
  k::Act act = k::Act::none;  // fused epilogue
  TId residual = -1;          // fused residual (also the last input)
};
struct AddRowP {  // [x]
  static constexpr Op kOp = Op::add_row;
  const float* v = nullptr;  // (cols)
};
struct ActP {  // [x]
  static constexpr Op kOp = Op::act;
  k::Act act = k::Act::none;
};
struct AddP {  // [a, b]
  static constexpr Op kOp = Op::add;
  float alpha = 1, beta = 1;
};
struct LayerNormP {  // [x]
  static constexpr Op kOp = Op::layernorm;
  const float* gamma = nullptr;  // null: no affine
  const float* beta = nullptr;
  float eps = 0;
};
// x holds `repeat` stacked batches of items that share ss (LPA's two persons, stacked):
// row r is item (r / rows_per_item) mod items.
struct ModulateP {  // [x, ss (items, 2C)]
  static constexpr Op kOp = Op::modulate;
  Dim rows_per_item = 1;
  int64_t repeat = 1;
};
// zero_padded's parameters, ahead of ZeroPaddedP: an adaln may take them over (fusion).
struct PadRows {
  int64_t items = 1;
  Dim T = 1;
  IntSlot valid = IntSlot::valid;
  int64_t repeat = 1;
};
struct AdaLnP {  // [x, ss] (fusion of layernorm + modulate (+ silu) (+ zero_padded))
  static constexpr Op kOp = Op::adaln;
  Dim rows_per_item = 1;
  float eps = 0;
  bool silu = false;
  int64_t repeat = 1;
  bool zero_padded = false;  // then rows past the valid lengths of `pad` are set to 0 after
  PadRows pad;
};
struct GroupNormP {  // [x]
  static constexpr Op kOp = Op::groupnorm;
  int64_t groups = 1;
  const float* gamma = nullptr;
  const float* beta = nullptr;
  float eps = 0;
};
struct MulActP {  // [x, gate]
  static constexpr Op kOp = Op::mul_act;
  k::Act act = k::Act::none;
};
struct MulColP {  // [a, b]
  static constexpr Op kOp = Op::mul_col;
  const float* v = nullptr;  // (cols)
};
struct AttentionP {  // [q, k, v]
  static constexpr Op kOp = Op::attention;
  k::AttnDesc d;  // B, H, dh, scale, zero_attn, causal (Nq, Nk and the lds set at run time)
  Dim Nq = 1, Nk = 1;
  IntSlot kv_valid = IntSlot::none;
};
// The two-person sequence ops: items of T frames per person, C channels.
struct SeqDims {
  int64_t items = 1;
  Dim T = 1;
  int64_t C = 0;
};
struct InterleaveP : SeqDims {  // [a, b]
  static constexpr Op kOp = Op::interleave;
};
struct SplitSumP : SeqDims {  // [X]
  static constexpr Op kOp = Op::split_sum;
};
struct SplitSumInterleaveP : SeqDims {  // [X] (fusion of split_sum + interleave)
  static constexpr Op kOp = Op::split_sum_interleave;
};
// [x] with repeat * items * T rows, or `repeat` inputs of items * T rows each, stacked in
// order into the output: `repeat` batches of items that share the valid lengths.
struct ZeroPaddedP : PadRows {
  static constexpr Op kOp = Op::zero_padded;
};
struct Conv1dP {  // [x (, residual)]
  static constexpr Op kOp = Op::conv1d;
  int64_t items = 1;
  Dim T = 1;
  const float* W = nullptr;  // (Cout, Cin, Kw)
  const float* bias = nullptr;
  int64_t Cin = 0, Cout = 0, Kw = 1, dil = 1;
  k::Act act = k::Act::none;
  TId residual = -1;
};
struct DwConvP {  // [x]
  static constexpr Op kOp = Op::dwconv;
  int64_t items = 1;
  Dim N = 1;
  const float* W = nullptr;  // (C, Kw)
  int64_t Kw = 1;
  const float* bias = nullptr;
  bool silu = false, reverse = false;
};
struct TokenShiftP {  // [x]
  static constexpr Op kOp = Op::token_shift;
  int64_t items = 1;
  Dim N = 1;
  int64_t hs = 64, shift = 1;
};
struct Wkv6P {  // [r, k, v, w]
  static constexpr Op kOp = Op::wkv6;
  const float* u = nullptr;
  int64_t items = 1;
  Dim N = 1;
  int64_t hs = 64;
  bool bidirectional = false;
};
struct ScanP {  // [u, delta, B, C, z (, accumulate_into)]
  static constexpr Op kOp = Op::scan;
  const float* dt_bias = nullptr;
  const float* A = nullptr;
  const float* D = nullptr;
  int64_t items = 1;
  Dim N = 1;
  bool reverse = false;
  bool accumulate = false;  // y = accumulate_into + scan(...)
};
struct GatherP {  // []
  static constexpr Op kOp = Op::gather;
  const float* table = nullptr;  // (table_rows, cols)
  int64_t table_rows = 0, cols = 0;
  Dim rows = 1;
};
struct PickRowsP {  // [x]
  static constexpr Op kOp = Op::pick_rows;
  int64_t items = 1;
  Dim N = 1;
};
struct CopyP {  // [x]
  static constexpr Op kOp = Op::copy;
};

// In the order of Op (checked in ops.cpp).
using OpParams =
    std::variant<MatmulP, AddRowP, ActP, AddP, LayerNormP, ModulateP, AdaLnP, GroupNormP, MulActP,
                 MulColP, AttentionP, InterleaveP, SplitSumP, SplitSumInterleaveP, ZeroPaddedP,
                 Conv1dP, DwConvP, TokenShiftP, Wkv6P, ScanP, GatherP, PickRowsP, CopyP>;

struct Node {
  std::vector<TId> in;
  TId out = -1;
  std::string name;
  OpParams p;
  TId scratch = -1;   // a planned workspace tensor the kernel needs (conv1d's im2col)
  bool dead = false;  // removed by a fusion pass
  Op op() const { return Op(p.index()); }
  template <class P>
  P& as() {
    return std::get<P>(p);
  }
  template <class P>
  const P& as() const {
    return std::get<P>(p);
  }
};

}  // namespace tmo::g
