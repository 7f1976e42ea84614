// The denoiser network (x0 prediction) of TIMotion (Transformer, RWKV or Mamba mixer, with or
// without LPA) and InterGen, built once as a graph for a batch of B pairs and at most T frames;
// set_frames(T') runs it at any T' <= T without recompiling.
//
// Layout inside the graph: each person is a (B*T, C) matrix (B items of T frames); TIMotion's
// blocks interleave the two into X (B*2T, 2C) and split-sum back (official-models.md).
//
// Two programs: the network proper, and the embedding program that computes what depends only
// on (t, cond) — emb = time_embed(pe[t]) + text_embed(cond) and every AdaLN's Linear(SiLU(emb))
// — for `embed_steps` timesteps at once. A sampler knows all its timesteps in advance
// (set_schedule), so these weight-bandwidth-bound products with B rows become one product with
// embed_steps * B rows, run once per embed_steps network calls; run() copies the current
// step's rows into the network's inputs.
#pragma once
#include <memory>
#include <string>
#include <vector>

#include "graph/graph.h"
#include "models/model_file.h"

namespace tmo {

// One AdaLN's [scale | shift] = Linear(SiLU(emb)): an input of the network, an output of the
// embedding program.
struct AdaProjection {
  std::string name;
  const float* W = nullptr;
  const float* bias = nullptr;
  int64_t n = 0;    // 2 * width
  g::TId in = -1;   // network input (B, n)
  g::TId out = -1;  // embedding output (embed_steps * B, n)
};

class Denoiser {
 public:
  // B: pairs per network call (a CFG step passes 2 x prompts); T: frames, the maximum the
  // program is compiled (and its memory planned) for, and the initial frame count.
  // embed_steps: timesteps per embedding run (1: computed at every call).
  Denoiser(std::shared_ptr<const ModelFile> model, int64_t B, int64_t T,
           const g::CompileOptions& opt = {}, int64_t embed_steps = 1);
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
  // The timesteps a sampler will pass, in call order (each for all B rows): when run() meets
  // one of them, the embeddings of it and the next embed_steps - 1 are computed together.
  void set_schedule(const std::vector<int32_t>& steps);
  void run();  // no heap allocation
  // Output: x0 prediction of person p (0, 1) of item b at frame t: out(p)[ (b*T + t) * 262 + j ]
  const float* out(int p);
  // Copies the prediction into (B, T, 524) layout.
  void read(float* dst);

  g::Program& program() { return *prog_; }
  g::Program& embed_program() { return *emb_prog_; }
  int64_t embed_runs() const { return emb_runs_; }  // embedding runs so far
  const ModelFile& model() const { return *model_; }

 private:
  void build_timotion(g::Graph& G, g::TId& a, g::TId& b);
  void build_intergen(g::Graph& G, g::TId& a, g::TId& b);
  void build_embedding(const g::CompileOptions& opt);
  int64_t find_slot() const;
  void fill_embeddings();
  std::shared_ptr<const ModelFile> model_;
  int64_t B_, T_, T_max_, C_, P_, Kc_;
  g::TId x_ = -1, out_a_ = -1, out_b_ = -1, pe_tiled_ = -1, e_temb_ = -1, e_cond_ = -1;
  std::unique_ptr<g::Program> prog_, emb_prog_;
  std::vector<AdaProjection> ada_;
  const float* pe_ = nullptr;      // timestep embedding table
  const float* seq_pe_ = nullptr;  // positional table, B copies of pe[:T] go to pe_tiled_
  std::vector<int32_t> valid_, valid2_;
  std::vector<float> cond_, emb_cond_;       // the caller's cond; the one the table was made from
  std::vector<int32_t> t_, slot_t_, sched_;  // current t; t of each table slot (-1: none)
  int64_t emb_runs_ = 0;
};

}  // namespace tmo
