// Internal to graph/: the op table (graph/ops.cpp) and what its functions see at compile and
// run time. Not part of the public headers.
#pragma once
#include <memory>
#include <string>
#include <vector>

#include "graph/graph.h"

namespace tmo::g {

// The kernel objects one node creates at compile (matrix products, convolutions).
struct NodeKernels {
  std::unique_ptr<k::Matmul> mm;
  std::unique_ptr<k::ExternalMatmul> dm;  // oneDNN's, through k::make_onednn_matmul
  std::unique_ptr<k::Conv1d> conv;
  double flops = 0;  // per run, at the current frame count
  // bf16 handoff (Program::handoff_bf16): the node writes its output in bf16 straight into
  // the next product's bf16 input (rows out_bf16_ld apart), and that product reads it there
  // (in_bf16) instead of converting the f32 tensor, which nobody then writes or reads.
  uint16_t* out_bf16 = nullptr;
  int64_t out_bf16_ld = 0;
  bool in_bf16 = false;
};

// What an executor reads at run time: tensors at the current frame count, the arena, the
// caller's integer arrays.
struct Exec {
  const std::vector<Tensor>& ts;
  float* arena;
  const std::vector<std::vector<int32_t>>& ints;
  int64_t frames;  // the program's current frame count (Dims are evaluated at it)
  bool bf16;       // bf16 precision (attention in bf16 where the CPU has AVX512-BF16)
  float* ptr(TId t) const;
  const int32_t* slot(IntSlot s) const;  // null when the caller set none
};

// Storage of tensor `id`: a weight's pointer, or its place in the arena.
float* tensor_storage(const std::vector<Tensor>& ts, float* arena, TId id);

struct Shape {
  Dim rows;
  int64_t cols = 0;
};

// One op: everything about it but its kernel.
struct OpInfo {
  Op op;
  const char* name;               // op_name, the DOT label's first line, the profile's row
  size_t inputs_min, inputs_max;  // arity
  // Shape rule: checks the inputs against the parameters, fills the parameters that follow
  // from the inputs (a product's K, attention's lengths) and gives the output's shape.
  Shape (*shape)(const Graph&, const std::vector<TId>& in, OpParams& p, const std::string& name);
  double (*flops)(const Graph&, const Node&, int64_t frames);  // per run (0: not counted)
  std::string (*label)(const Node&);                           // DOT detail ("" for none)
  // Kernel objects, created once at compile; may add a workspace tensor (Node::scratch).
  void (*compile)(Graph&, const CompileOptions&, Node&, NodeKernels&);
  void (*run)(const Exec&, const Node&, NodeKernels&);  // allocates nothing
};
const OpInfo& op_info(Op op);

}  // namespace tmo::g
