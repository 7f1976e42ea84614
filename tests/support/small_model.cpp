#include "support/small_model.h"

#include "kernels/error.h"
#include "models/model_file.h"
#include "models/synthetic.h"

namespace tmo::test {

ModelConfig small_config(const std::string& preset) {
  ModelConfig c = preset_config(preset);
  c.clip_width = 64;
  c.clip_heads = 1;
  c.clip_ff = 256;
  c.text_enc_ff = 128;
  c.text_enc_heads = 2;
  c.max_len = 1000;  // the least a model may have: a pe row per diffusion step
  c.default_frames = 64;
  return c;
}

std::string load_error(std::vector<uint8_t> bytes) {
  try {
    ModelFile::from_memory(std::move(bytes), "m.safetensors");
  } catch (const Error& e) {
    return e.what();
  }
  return "OK";
}

uint64_t header_length(const std::vector<uint8_t>& bytes) {
  uint64_t n = 0;
  for (int i = 7; i >= 0; --i) n = (n << 8) | bytes[size_t(i)];
  return n;
}

std::vector<uint8_t> header_bytes(const std::string& header) {
  // reserve and append (not a sized vector then insert): GCC 12 at -O3 warns falsely
  // (-Warray-bounds) on the latter.
  std::vector<uint8_t> r;
  r.reserve(8 + header.size());
  for (int i = 0; i < 8; ++i) r.push_back(uint8_t(uint64_t(header.size()) >> (8 * i)));
  r.insert(r.end(), header.begin(), header.end());
  return r;
}

std::vector<uint8_t> edit_header(const std::vector<uint8_t>& bytes,
                                 const std::function<void(nlohmann::json&)>& f) {
  const uint64_t n = header_length(bytes);
  nlohmann::json h = nlohmann::json::parse(bytes.begin() + 8, bytes.begin() + 8 + long(n));
  f(h);
  std::vector<uint8_t> r = header_bytes(h.dump());
  r.insert(r.end(), bytes.begin() + 8 + long(n), bytes.end());
  return r;
}

}  // namespace tmo::test
