// libFuzzer: arbitrary bytes as the model configuration JSON of a model file's __metadata__
// (models/config.h config_from_json). tmo::Error is the only allowed outcome besides success;
// a config that parses is valid and survives a round trip through config_to_json unchanged.
#include <cstdint>
#include <cstdlib>
#include <string>

#include "kernels/error.h"
#include "models/config.h"

extern "C" int LLVMFuzzerTestOneInput(const uint8_t* data, size_t size) {
  const std::string text(reinterpret_cast<const char*>(data), size);
  try {
    tmo::ModelConfig c = tmo::config_from_json(text, "fuzz");
    tmo::validate_config(c, "fuzz");  // must not throw: it passed once
    const std::string again = tmo::config_to_json(c);
    if (tmo::config_to_json(tmo::config_from_json(again, "again")) != again) std::abort();
    if (!(c.default_cfg >= 0 && c.default_cfg <= tmo::kMaxCfg)) std::abort();
    // a generator's timestep embedding has a row per training step; the evaluator has no
    // diffusion, so its train_steps bounds only default_steps
    if (c.arch != tmo::Arch::evaluator && c.max_len < c.train_steps) std::abort();
    if (c.default_frames > c.max_len || c.default_steps > c.train_steps) std::abort();
  } catch (const tmo::Error&) {
  }
  return 0;
}
