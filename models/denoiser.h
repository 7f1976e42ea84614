// The denoiser network (x0 prediction) of TIMotion (Transformer, RWKV or Mamba mixer, with or
// without LPA) and InterGen, built once as a graph for a batch of B pairs and at most T frames;
// set_frames(T') runs it at any T' <= T without recompiling.
//
// Layout inside the graph: each person is a (B*T, C) matrix (B items of T frames); TIMotion's
// blocks interleave the two into X (B*2T, 2C) and split-sum back (official-models.md).
#pragma once
#include <memory>
#include <vector>

#include "graph/graph.h"
#include "models/model_file.h"

namespace tmo {

class Denoiser {
 public:
  // B: pairs per network call (a CFG step passes 2 x prompts); T: frames, the maximum the
  // program is compiled (and its memory planned) for, and the initial frame count.
  Denoiser(std::shared_ptr<const ModelFile> model, int64_t B, int64_t T,
           const g::CompileOptions& opt = {});
  int64_t batch() const { return B_; }
  int64_t frames() const { return T_; }          // current frame count
  int64_t max_frames() const { return T_max_; }  // compiled maximum
  // Runs the next calls at T frames, 1 <= T <= max_frames(): x(), out() and read() are then
  // (B, T, ...) compact; the valid lengths are reset to T. No allocation, no recompiling.
  void set_frames(int64_t T);
  int64_t motion_dim() const { return 2 * P_; }  // 524

  // Inputs, written in place before run():
  float* x();                            // (B, T, 524) normalized motion
  void set_timesteps(const int32_t* t);  // B original-scale steps (0..999)
  float* cond();  // (B, 768) text conditions (zeros for the unconditional half)
  void set_lengths(const int32_t* valid);  // B valid frame counts (null: all T)
  void run();                              // no heap allocation
  // Output: x0 prediction of person p (0, 1) of item b at frame t: out(p)[ (b*T + t) * 262 + j ]
  const float* out(int p);
  // Copies the prediction into (B, T, 524) layout.
  void read(float* dst);

  g::Program& program() { return *prog_; }
  const ModelFile& model() const { return *model_; }

 private:
  void build_timotion(g::Graph& G, g::TId& a, g::TId& b, g::TId semb);
  void build_intergen(g::Graph& G, g::TId& a, g::TId& b, g::TId semb);
  std::shared_ptr<const ModelFile> model_;
  int64_t B_, T_, T_max_, C_, P_;
  g::TId x_ = -1, temb_ = -1, cond_ = -1, out_a_ = -1, out_b_ = -1, pe_tiled_ = -1;
  std::unique_ptr<g::Program> prog_;
  const float* pe_ = nullptr;      // timestep embedding table
  const float* seq_pe_ = nullptr;  // positional table, B copies of pe[:T] go to pe_tiled_
  std::vector<int32_t> valid_, valid2_;
};

}  // namespace tmo
