// libFuzzer: arbitrary bytes as a safetensors file (graph/safetensors.h st::parse), then as a
// model file (models/model_file.h ModelFile::from_memory) and, when one loads, its tokenizer.
// tmo::Error is the only allowed outcome besides success; a violated invariant aborts.
#include <cstdint>
#include <cstdlib>
#include <vector>

#include "graph/safetensors.h"
#include "models/model_file.h"
#include "models/tokenizer.h"

namespace {

void require(bool ok) {
  if (!ok) std::abort();
}

// What parse() promises of a header it returns.
void check_header(const tmo::st::Header& h, size_t size) {
  require(h.data_offset >= 8 && h.data_offset <= size && h.data_size == size - h.data_offset);
  for (size_t i = 0; i < h.tensors.size(); ++i) {
    const tmo::st::TensorInfo& t = h.tensors[i];
    require(t.begin <= t.end && t.end <= h.data_size);
    require(t.end - t.begin == t.numel() * tmo::st::dtype_size(t.dtype));
    require(i == 0 || h.tensors[i - 1].name < t.name);
    require(h.find(t.name) == &t);
  }
}

}  // namespace

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  try {
    check_header(tmo::st::parse(data, size, "fuzz"), size);
  } catch (const tmo::Error&) {
  }
  try {
    auto m = tmo::ModelFile::from_memory(std::vector<uint8_t>(data, data + size), "fuzz");
    // Touch every weight's first and last element: the ranges must be readable.
    volatile float sink = 0;
    for (const std::string& n : m->names()) {
      int64_t k = m->numel(n);
      if (k > 0) sink = sink + m->f32(n)[0] + m->f32(n)[k - 1];
    }
    require(m->mean().size() == 262 && m->std().size() == 262);
    tmo::Tokenizer tok(m->merges());
    require(tok.vocab_size() == m->vocab_size());
    std::vector<int32_t> ids = tok.context("a person waves", m->config().clip_ctx);
    for (int32_t id : ids) require(id >= 0 && id < tok.vocab_size());
  } catch (const tmo::Error&) {
  }
  return 0;
}
