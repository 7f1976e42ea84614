// The engine's model file (docs/model-format.md): a safetensors file holding every weight of
// one model under its official state-dict name without the "model." prefix, plus
//   tokenizer.merges   U8 [n]   the BPE merges, "a b" per line, '\n'-joined, rank order
//                               (shape [0]: a byte-level vocabulary without merges)
//   normalizer.mean    F32 [262]
//   normalizer.std     F32 [262]
// and __metadata__ {"format": "timotion", "format_version": "1", "config": <ModelConfig JSON>}.
// Weights may be stored as F32, BF16 or F16; the engine reads float32 only.
#pragma once
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <mutex>
#include <string>
#include <vector>

#include "graph/graph.h"
#include "graph/safetensors.h"
#include "kernels/kernels.h"
#include "models/config.h"
#include "models/weights.h"

namespace tmo {

struct TensorSpec {
  std::string name;
  std::vector<int64_t> shape;
};

// THE list of weight tensors an architecture needs (the extras above not included), in the
// order the official state dict has them.
std::vector<TensorSpec> expected_tensors(const ModelConfig& c);

// The largest weight magnitude a model file may hold (larger ones overflow float32 in the
// first products; real checkpoints stay far below). NaN and infinities are refused too.
inline constexpr float kMaxWeight = 1e20f;

// Names of the extra (non-weight) tensors.
// The evaluator (InterCLIP): embeddings of 512, motion features per person without the 4 foot
// contacts (262 - 4).
inline constexpr int64_t kEvalEmbedDim = 512;
inline constexpr int64_t kEvalMotionFeatures = 258;

// Names of the extra (non-weight) tensors (the normalizer is optional for the evaluator,
// which reads denormalized motion).
inline constexpr const char* kMergesName = "tokenizer.merges";
inline constexpr const char* kMeanName = "normalizer.mean";
inline constexpr const char* kStdName = "normalizer.std";
// Token rows of a vocabulary with `merges` merges: 256 bytes, 256 bytes + </w>, the merges,
// <|startoftext|>, <|endoftext|>.
inline int64_t vocab_rows(int64_t merges) { return 512 + merges + 2; }

// "a b\nc d..." -> the number of merge lines (0 for "").
int64_t count_merges(const std::string& merges);

// The __metadata__ of a model file with this config.
std::map<std::string, std::string> model_metadata(const ModelConfig& c);

class ModelFile {
 public:
  // Opens (mmap, read-only) and validates a model file; throws tmo::Error naming the file and
  // the tensor or config field at fault.
  static std::shared_ptr<const ModelFile> open(const std::string& path);
  static std::shared_ptr<const ModelFile> from_memory(std::vector<uint8_t> bytes,
                                                      const std::string& name);

  const ModelConfig& config() const { return config_; }
  const std::string& path() const { return path_; }
  uint64_t file_size() const { return file_->size(); }

  bool has(const std::string& name) const { return tensors_.count(name) > 0; }
  // float32 data of a weight (zero-copy into the map for aligned F32; BF16/F16 converted once at
  // load). Throws if the model has no such weight.
  const float* f32(const std::string& name) const;
  const std::vector<int64_t>& shape(const std::string& name) const;
  int64_t numel(const std::string& name) const;
  std::vector<std::string> names() const;  // weights only, sorted

  const std::string& merges() const { return merges_; }
  int64_t vocab_size() const { return config_.clip_vocab; }
  const std::vector<float>& mean() const { return mean_; }      // 262 (empty: none, evaluator)
  const std::vector<float>& std() const { return std_; }        // 262 (empty: none, evaluator)
  std::string storage_dtype() const { return storage_dtype_; }  // "f32" | "bf16" | "f16" | "mixed"
  // Every decoder.net. tensor but the pe buffers.
  int64_t denoiser_parameters() const;
  // denoiser_parameters(), or for the evaluator every tensor but the pe buffer.
  int64_t parameters() const;

  // Weights derived from stored ones (a column slice, a transposition, -exp(A_log), a halved
  // projection; models/weights.cpp makes them at load): made once per model on first use by
  // `make` (which fills n floats), then shared by every program and context; the pointer lives
  // as long as the model. Thread-safe. `key` names the derivation
  // ("blocks.0.linear.weight[:, :C]").
  const float* derived(const std::string& key, int64_t n,
                       const std::function<void(float*)>& make) const;
  // The packed weights of every program compiled on this model (g::PackCache): a weight is
  // packed once per layout, however many programs and contexts use it.
  g::PackCache& packs() const { return *packs_; }
  // Every weight, typed per block (models/weights.h), resolved and derived once at load.
  const ModelWeights& weights() const { return weights_; }

 private:
  struct Entry {
    std::vector<int64_t> shape;
    const float* data = nullptr;
    int64_t numel = 0;
  };
  static std::shared_ptr<const ModelFile> load(std::unique_ptr<st::File> f);
  ModelFile() = default;
  std::unique_ptr<st::File> file_;
  std::string path_;
  ModelConfig config_;
  std::map<std::string, Entry> tensors_;
  std::vector<std::vector<float>> owned_;  // converted BF16/F16 (and unaligned F32) tensors
  mutable std::mutex derived_mu_;
  mutable std::map<std::string, std::vector<float>> derived_;  // node-based: stable data()
  std::unique_ptr<g::PackCache> packs_ = std::make_unique<g::PackCache>();
  ModelWeights weights_;
  std::string merges_;
  std::vector<float> mean_, std_;
  std::string storage_dtype_;
};

// The line commands print to stderr when they load a synthetic model ("" when not synthetic):
// "note: M has random weights (synthetic preset X): its motion is noise; ..."
std::string synthetic_notice(const ModelFile& m);

// "M is an evaluator model ...": what the denoiser and the text condition say when given one.
std::string evaluator_not_a_generator(const ModelFile& m);

// Float conversions used by the loader: the kernels' (exact; round-to-nearest-even for
// float -> bf16), one definition for the whole engine.
using k::bf16_to_f32;
using k::f16_to_f32;
using k::f32_to_bf16;

}  // namespace tmo
