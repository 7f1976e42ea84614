// The configuration of a small synthetic model for tests that copy or rewrite whole files, and
// the helpers those tests share to corrupt a file image and see what loading it says.
#pragma once
#include <cstdint>
#include <functional>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "models/config.h"

namespace tmo::test {

// preset_config(preset) with a narrow text tower (CLIP width 64, 1 head) and the shortest pe
// tables a model may have (max_len 1000, a row per diffusion step): tiny-transformer makes a
// ~2.7 MB file.
ModelConfig small_config(const std::string& preset);

// The error ModelFile::from_memory gives for a file image (named m.safetensors), or "OK".
std::string load_error(std::vector<uint8_t> bytes);

// The header length n a safetensors image starts with (its first 8 bytes, little-endian).
uint64_t header_length(const std::vector<uint8_t>& bytes);
// The first 8 + n bytes of a safetensors image whose header is `header` (n bytes).
std::vector<uint8_t> header_bytes(const std::string& header);
// The image re-serialised with its header JSON edited by f; the data section stays as it was.
std::vector<uint8_t> edit_header(const std::vector<uint8_t>& bytes,
                                 const std::function<void(nlohmann::json&)>& f);

}  // namespace tmo::test
