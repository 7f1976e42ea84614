// The text condition: CLIP's text tower, ln_final, TIMotion's two post-norm
// TransformerEncoderLayers, clip_ln and the EOT-row pick, as one compiled graph.
// (official-models.md, "Text condition").
#pragma once
#include <memory>
#include <string>
#include <vector>

#include "graph/graph.h"
#include "models/model_file.h"
#include "models/tokenizer.h"

namespace tmo {

class TextEncoder {
 public:
  // Compiled for up to max_batch prompts (77 tokens each).
  TextEncoder(std::shared_ptr<const ModelFile> model, int64_t max_batch,
              const g::CompileOptions& opt = {});
  // ids: B x 77 token ids (zero padded), B <= max_batch. Returns B x 768 conditions.
  std::vector<float> encode_ids(const std::vector<int32_t>& ids, int64_t B);
  // texts -> ids (tokenizer of the model file) -> conditions.
  std::vector<float> encode(const std::vector<std::string>& texts);
  std::vector<int32_t> tokenize77(const std::string& text) const;  // zero-padded to 77
  const Tokenizer& tokenizer() const { return tok_; }
  int64_t width() const { return width_; }
  const g::Program& program() const { return *prog_; }

 private:
  std::shared_ptr<const ModelFile> model_;
  Tokenizer tok_;
  int64_t max_batch_, ctx_, width_;
  g::TId out_ = -1;
  std::unique_ptr<g::Program> prog_;
};

}  // namespace tmo
