// What the subcommands share: loading a model (or the embedded default), reading and checking
// .npy inputs, threads and precision, the progress bar and the profile table.
#pragma once
#include <initializer_list>
#include <cstdint>
#include <memory>
#include <string>
#include <vector>

#include "graph/graph.h"
#include "graph/npy.h"
#include "models/model_file.h"

namespace tmo::cli {

// The model at `path`; with an empty path the embedded default (a synthetic model of the
// `transformer` preset made on the fly, seed 0). Prints the random-weights notice for
// synthetic models to stderr.
std::shared_ptr<const ModelFile> load_model(const std::string& path);
// ModelFile::open with clearer errors for files that are not models (a .npy, random bytes).
std::shared_ptr<const ModelFile> open_model(const std::string& path);
std::shared_ptr<const ModelFile> load_preset(const std::string& preset, uint64_t seed);

// Sets OpenMP's thread count (0: leave the default). Rejects negative counts.
void set_threads(int n);
// "fp32" | "bf16" -> compile options.
// matmul: "native" (the engine's kernels) | "onednn" (oneDNN's primitive, for comparison).
g::CompileOptions compile_options(const std::string& precision, bool profile,
                                  const std::string& matmul = "native");

// Reads a float32 .npy and checks its shape: -1 in `want` matches any size. `what` names the
// option in errors ("--noise").
NpyArray read_f32(const std::string& path, const std::vector<int64_t>& want,
                  const std::string& what);
// Fails if any value is NaN or infinite.
void require_finite(const NpyArray& a, const std::string& what);

// The output folder exists and is writable (checked before long work starts).
void check_writable(const std::string& path, const std::string& what);

// A one-line progress bar on stderr when it is a terminal; otherwise nothing.
class Progress {
 public:
  explicit Progress(std::string label);
  bool operator()(int done, int total);  // always true (no cancellation from the CLI)
  ~Progress();

 private:
  std::string label_;
  bool tty_;
  double start_;
  bool drawn_ = false;
};

// Per-op time table of the network and embedding programs (stderr).
void print_profile(std::initializer_list<const g::Program*> progs, double total_seconds, int runs);

}  // namespace tmo::cli
