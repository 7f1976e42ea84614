// The static graph: a small IR the models build once, and the executor that runs it.
//
// Tensors are 2-D row-major matrices (rows x cols, leading dim ld); sequence structure
// (items of N rows) is a parameter of the nodes that need it. Sizes that depend on the frame
// count T (B*T rows, 2T positions, a view starting at row b*T) are Dims (graph/dim.h), affine
// in T: a graph is built for a maximum T, compiled (and memory-planned) once at that T, and
// Program::set_frames(T') runs it at any 1 <= T' <= T_max, tensors stored compactly for T'
// (item b from row b*T'), inside the slots planned for T_max. Kinds:
//   input    - written by the caller before run() (x, t-embeddings, text condition, ...)
//   weight   - a read-only pointer owned elsewhere (the model file) or by the graph (constant)
//   arena    - an intermediate; its storage is planned into one arena at compile time
//   view     - rows/cols window of another tensor (same storage, no copy)
// Nodes: input tensor ids, one output tensor and one op's typed parameters (graph/ops.h). Each
// op's shape rule, FLOPs, DOT label and executor are one entry of the op table
// (graph/ops.cpp); the builder methods below fill its parameters. Program compiles a Graph:
// fusion passes, kernel objects created (the engine's own kernels; oneDNN's primitive only when
// CompileOptions::onednn_matmul asks), memory planned; run() walks the nodes through the table
// and performs no heap allocation.
#pragma once
#include <chrono>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "graph/dim.h"
#include "graph/ops.h"
#include "kernels/aligned.h"
#include "kernels/error.h"
#include "kernels/kernels.h"

namespace tmo::g {

enum class Kind : uint8_t { input, weight, arena, view };

struct Tensor {
  std::string name;
  Kind kind = Kind::arena;
  // rows and row_off are sym_rows and sym_row_off at the current frame count (the executor
  // reads these); cols, ld and col_off never depend on T.
  int64_t rows = 0, cols = 0, ld = 0;
  Dim sym_rows;
  // view: window of `base` starting at (row_off, col_off)
  TId base = -1;
  int64_t row_off = 0, col_off = 0;
  Dim sym_row_off;
  const float* wptr = nullptr;  // weight
  int owned_const = -1;         // index into Graph::consts_ for graph-owned weights
  bool is_output = false;
  // planning
  int64_t offset = -1;  // in floats, into the arena (root tensors only)
  int first = -1, last = -1;
};

struct NodeKernels;  // graph/ops_impl.h

class Graph {
 public:
  // max_frames: the largest T the graph's Dims are evaluated at (0: a graph whose sizes do
  // not depend on T). Every T-dependent size is checked at T = 1 and T = max_frames (affine
  // in T, so it then holds for every T in between); rows never shrink as T grows.
  Graph() = default;
  explicit Graph(int64_t max_frames);
  int64_t max_frames() const { return max_frames_; }
  int64_t at(Dim d) const;  // d at max_frames (the size the graph is built and planned for)

  // ---- tensors
  TId input(const std::string& name, Dim rows, int64_t cols);
  // Weights and constants have fixed rows; a view of one may have T-dependent rows
  // (e.g. pe[:T]) but not a T-dependent row offset.
  TId weight(const std::string& name, const float* p, int64_t rows, int64_t cols);
  TId constant(const std::string& name, std::vector<float> data, int64_t rows, int64_t cols);
  TId view(TId base, Dim row_off, Dim rows, int64_t col_off, int64_t cols);
  void mark_output(TId t);
  const float* const_data(int idx) const { return consts_[idx]->data(); }
  bool owns(const float* p) const;  // p points into a graph-owned constant
  // A graph-owned copy of a weight (e.g. a column slice of a matrix) that lives as long as
  // the graph and its programs.
  const float* own(std::vector<float> data);

  // ---- ops (shape rules)
  // Linear: y = act(x W^T + bias) + residual; W (N, x.cols). Emitted as matmul, add_row, act,
  // add nodes; the fusion pass folds them into one matmul epilogue.
  TId linear(TId x, const float* W, int64_t N, const float* bias, k::Act act = k::Act::none,
             TId residual = -1, const std::string& name = "");
  TId act(TId x, k::Act a, const std::string& name = "");
  TId add(TId a, TId b, float alpha = 1, float beta = 1, const std::string& name = "");
  TId layernorm(TId x, const float* gamma, const float* beta, float eps,
                const std::string& name = "");
  // AdaLN: LN(x; no affine, eps) * (1 + ss[item, :C]) + ss[item, C:2C], item = row / rows_per_item.
  // Emitted as layernorm + modulate (+ act silu); fused into adaln. repeat > 1: x stacks
  // `repeat` batches that share ss (item = (row / rows_per_item) mod ss.rows).
  TId adaln(TId x, TId ss, Dim rows_per_item, float eps, bool silu, const std::string& name = "",
            int64_t repeat = 1);
  TId groupnorm(TId x, int64_t groups, const float* gamma, const float* beta, float eps,
                const std::string& name = "");
  TId mul_act(TId x, TId gate, k::Act a, const std::string& name = "");
  TId mul_col(TId a, TId b, const float* v, const std::string& name = "");
  // q, k, v: views (rows = items*Nq / items*Nk, cols = H*dh). kv_valid from an IntSlot.
  // From d: B (items), H, dh, scale, zero_attn, causal; Nq and Nk are q.rows / B and
  // k.rows / B (so they follow T), d.Nq and d.Nk are not read.
  TId attention(TId q, TId k, TId v, const k::AttnDesc& d, IntSlot kv_valid,
                const std::string& name = "");
  // a, b: (B*T, C) each -> X (B*2T, 2C)
  TId interleave(TId a, TId b, int64_t B, Dim T, const std::string& name = "");
  // X (B*2T, 2C) -> (2*B*T, C): rows [0, BT) = a', [BT, 2BT) = b'
  TId split_sum(TId X, int64_t B, Dim T, const std::string& name = "");
  // x (items*T, C): rows t >= valid[item] zeroed, into a new tensor. repeat > 1: x stacks
  // `repeat` such batches sharing the valid lengths.
  TId zero_padded(TId x, int64_t items, Dim T, IntSlot valid, const std::string& name = "",
                  int64_t repeat = 1);
  // The same over xs (items*T rows each), stacked in order into one (xs.size()*items*T, C).
  TId zero_padded(const std::vector<TId>& xs, int64_t items, Dim T, IntSlot valid,
                  const std::string& name = "");
  // x (items*T, Cin) -> (items*T, Cout); W (Cout, Cin, Kw)
  TId conv1d(TId x, int64_t items, Dim T, const float* W, int64_t Cout, int64_t Kw, int64_t dil,
             const float* bias, k::Act act, TId residual = -1, const std::string& name = "");
  TId dwconv(TId x, int64_t items, Dim N, const float* W, int64_t Kw, const float* bias, bool silu,
             bool reverse, const std::string& name = "");
  TId token_shift(TId x, int64_t items, Dim N, int64_t hs, int64_t d, const std::string& name = "");
  TId wkv6(TId r, TId k, TId v, TId w, const float* u, int64_t items, Dim N, int64_t hs,
           bool bidirectional, const std::string& name = "");
  // y (+)= scan(u, delta, ...); pass accumulate_into >= 0 to add into an earlier scan output.
  TId scan(TId u, TId delta, TId Bm, TId Cm, TId z, const float* dt_bias, const float* A,
           const float* D, int64_t items, Dim N, bool reverse, TId accumulate_into = -1,
           const std::string& name = "");
  TId gather(const float* table, int64_t table_rows, int64_t cols, Dim rows,
             const std::string& name = "");
  TId pick_rows(TId x, int64_t items, Dim N, const std::string& name = "");
  TId copy(TId x, const std::string& name = "");

  // Any op: its shape rule (graph/ops.cpp) checks the inputs and parameters and gives the
  // output, a new tensor named `name` (default: the op's name). The methods above are this
  // with their parameters filled.
  TId add_op(std::vector<TId> in, OpParams p, const std::string& name = "");
  // A tensor of `floats` floats planned like an intermediate (a kernel's workspace).
  TId workspace(const std::string& name, int64_t floats);

  const std::vector<Tensor>& tensors() const { return tensors_; }
  const std::vector<Node>& nodes() const { return nodes_; }
  const Tensor& t(TId id) const { return tensors_[id]; }
  void check_dim(Dim d, const std::string& what) const;  // > 0 at T = 1 and max_frames

 private:
  friend class Program;
  TId new_tensor(const std::string& name, Dim rows, int64_t cols);
  int64_t max_frames_ = 0;
  std::vector<Tensor> tensors_;
  std::vector<Node> nodes_;
  std::vector<std::shared_ptr<std::vector<float>>> consts_;
};

// Weights packed for the matrix products and convolutions, shared by every program compiled
// with the same cache (the model holds one: ModelFile::packs()). A weight read by several
// products, programs or contexts is packed once per layout — InterGen's block weights (one
// set for both persons), and the weights of every context on one model. Keys are the weight's
// address (it must live as long as the cache: model-owned memory; graph-owned constants are
// never cached), shape and packed layout. Thread-safe.
class PackCache {
 public:
  std::shared_ptr<const k::PackedWeights> matmul(const float* W, const float* bias, int64_t K,
                                                 int64_t N, k::WType wtype);
  std::shared_ptr<const k::PackedWeights> conv1d(const k::Conv1dDesc& d, const float* W,
                                                 const float* bias);
  size_t bytes() const;    // packed bytes held
  size_t entries() const;  // packs held
  size_t hits() const;     // requests served by an existing pack

 private:
  struct Key {
    const float* W;
    const float* bias;
    int64_t K, N, kw;
    int layout;
    bool operator<(const Key& o) const;
  };
  std::shared_ptr<const k::PackedWeights> get(
      const Key& key, const std::function<std::shared_ptr<const k::PackedWeights>()>& make);
  mutable std::mutex mu_;
  std::map<Key, std::shared_ptr<const k::PackedWeights>> map_;
  size_t bytes_ = 0, hits_ = 0;
};

// Thrown by a Program's constructor when CompileOptions::progress returns false.
struct Cancelled : Error {
  Cancelled() : Error("cancelled") {}
};

struct CompileOptions {
  bool fuse = true;
  // With fuse, bf16 precision: producers write their product consumers' bf16 input directly
  // (Program::handoff_bf16; the same bits as converting). Off: every product converts.
  bool bf16_handoff = true;
  k::WType wtype = k::WType::f32;  // matrix-product weights: f32 or bf16 (bf16 also runs
                                   // attention in bf16 where the CPU has AVX512-BF16; see AttnDesc)
  bool profile = false;            // time every node
  // Matrix products through oneDNN's primitive instead of the native kernels (for comparison;
  // oneDNN allocates inside execute(), so run() is then no longer allocation-free).
  bool onednn_matmul = false;
  // Where packed weights come from (null: each product packs its own copy).
  PackCache* packs = nullptr;
  // Called as kernels are created, (done, total) over the graph's nodes; returning false
  // cancels the compile (the constructor throws Cancelled).
  std::function<bool(int64_t, int64_t)> progress;
};

struct NodeStat {
  std::string name;  // node name
  Op op;
  double seconds = 0;
  int64_t calls = 0;
  double flops = 0;  // per call
};

class Program {
 public:
  Program(std::shared_ptr<const Graph> graph, const CompileOptions& opt);
  ~Program();
  Program(const Program&) = delete;
  Program& operator=(const Program&) = delete;

  float* data(TId t);  // storage of an input/output (or any non-weight) tensor
  const Tensor& tensor(TId t) const { return g_->t(t); }
  void set_ints(IntSlot slot, const int32_t* v, size_t n);  // copied; size fixed at first set
  void run();                                               // no heap allocation
  // Frame count of the following runs: 1 <= frames <= graph().max_frames() (compiled at the
  // maximum). Re-evaluates every T-dependent size; inputs and outputs are then stored
  // compactly for `frames` (item b from row b * frames). No allocation, no re-planning.
  // The IntSlots stay the caller's (per run): valid lengths and picks must fit `frames`.
  void set_frames(int64_t frames);
  int64_t frames() const { return frames_; }

  size_t arena_bytes() const { return arena_floats_ * sizeof(float); }
  // Buffers the kernels hold besides the arena (bf16 activation copies of the products), not
  // counting the packed weights (the model's PackCache holds those).
  size_t kernel_buffer_bytes() const;
  size_t naive_bytes() const { return naive_floats_ * sizeof(float); }
  size_t live_nodes() const;
  double flops_per_run() const;
  // Products whose input a bf16 producer writes in place of their conversion
  // (Program::handoff_bf16; bf16 precision with the AVX512-BF16 kernels only).
  size_t bf16_handoffs() const;
  // The kernel of the program's matrix products (e.g. "tmo:bf16_gemm_32x32_amx"), "" without any.
  std::string matmul_kernel() const;
  // Verifies that no two tensors with overlapping lifetimes overlap in the arena and that every
  // tensor and view stays inside its storage, with the sizes at `frames` (default: the current
  // frame count); returns an empty string when sound, else a description of the first conflict.
  std::string check_plan() const { return check_plan(frames_); }
  std::string check_plan(int64_t frames) const;
  std::string dot() const;  // Graphviz of the compiled (fused) graph
  const std::vector<NodeStat>& stats() const { return stats_; }
  void reset_stats();
  const Graph& graph() const { return *g_; }

 private:
  void fuse();
  void fuse_split_interleave();
  void handoff_bf16();
  void plan();
  float* ptr(TId t);
  std::shared_ptr<Graph> g_;
  CompileOptions opt_;
  int64_t frames_ = 0;
  k::detail::Aligned<float> arena_storage_;  // 64-byte aligned (huge pages when large)
  float* arena_ = nullptr;
  size_t arena_floats_ = 0, naive_floats_ = 0;
  std::vector<std::unique_ptr<NodeKernels>> kerns_;  // per node
  std::vector<std::vector<int32_t>> ints_;
  std::vector<NodeStat> stats_;
};

}  // namespace tmo::g
