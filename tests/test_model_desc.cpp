// The typed model description (models/config.h, models/sizes.h): the config's strings are
// parsed once into enums, unknown ones refused by name; a model's train_steps must be the
// schedule's; a model file without one of its block tensors is refused naming it.
#include <gtest/gtest.h>

#include <functional>
#include <nlohmann/json.hpp>
#include <string>
#include <vector>

#include "diffusion/limits.h"
#include "diffusion/schedule.h"
#include "kernels/error.h"
#include "models/config.h"
#include "models/model_file.h"
#include "models/motion.h"
#include "models/sizes.h"
#include "models/synthetic.h"
#include "support/small_model.h"

namespace tmo {
namespace {

using json = nlohmann::json;

std::string config_error(const std::string& preset, const std::function<void(json&)>& edit) {
  json j = json::parse(config_to_json(preset_config(preset)));
  edit(j);
  try {
    config_from_json(j.dump(), "m");
  } catch (const Error& e) {
    return e.what();
  }
  return "OK";
}

TEST(ModelDesc, EnumsRoundTripThroughTheConfigStrings) {
  for (Arch a : {Arch::timotion, Arch::intergen, Arch::evaluator})
    EXPECT_EQ(parse_arch(to_string(a), "m"), a);
  for (Mixer x : {Mixer::transformer, Mixer::rwkv, Mixer::mamba})
    EXPECT_EQ(parse_mixer(to_string(x), "m"), x);
  for (Direction d : {Direction::bi, Direction::causal})
    EXPECT_EQ(parse_direction(to_string(d), "m"), d);
  for (const char* p : {"tiny-rwkv-causal", "tiny-mamba", "tiny-intergen", "tiny-evaluator"}) {
    ModelConfig c = preset_config(p);
    ModelConfig r = config_from_json(config_to_json(c), "m");
    EXPECT_EQ(r.arch, c.arch) << p;
    EXPECT_EQ(r.mixer, c.mixer) << p;
    EXPECT_EQ(r.direction, c.direction) << p;
  }
  EXPECT_EQ(preset_config("tiny-rwkv-causal").direction, Direction::causal);
  EXPECT_EQ(json::parse(config_to_json(preset_config("tiny-mamba")))["mixer"], "mamba");
}

TEST(ModelDesc, UnknownStringsAreRefusedByName) {
  EXPECT_EQ(config_error("tiny-rwkv", [](json& c) { c["mixer"] = "lstm"; }),
            "m: config field 'mixer' must be transformer, rwkv or mamba (got lstm)");
  EXPECT_EQ(config_error("tiny-rwkv", [](json& c) { c["direction"] = "bidirectional"; }),
            "m: config field 'direction' must be bi or causal (got bidirectional)");
  EXPECT_EQ(config_error("tiny-intergen", [](json& c) { c["arch"] = "Intergen"; }),
            "m: config field 'arch' must be timotion, intergen or evaluator (got Intergen)");
  EXPECT_EQ(config_error("tiny-intergen", [](json& c) { c["mixer"] = "rwkv"; }),
            "m: config field 'mixer' must be transformer for intergen (got rwkv)");
  EXPECT_THROW(parse_mixer("RWKV", "m"), Error);  // exact strings only
  // An enum value no string names (a bad cast) is refused by validate_config too.
  ModelConfig c = preset_config("tiny-transformer");
  c.mixer = static_cast<Mixer>(7);
  EXPECT_THROW(validate_config(c, "m"), Error);
}

TEST(ModelDesc, TrainStepsMustBeTheSchedules) {
  EXPECT_EQ(diff::kTrainSteps, kTrainSteps);
  EXPECT_EQ(int(diff::cosine_alphas_cumprod().size()), kTrainSteps);
  for (int steps : {500, 999, 1001, 4000}) {
    const std::string e =
        config_error("tiny-transformer", [&](json& c) { c["train_steps"] = steps; });
    EXPECT_NE(e.find("m: config field 'train_steps' must be 1000 (the training steps of the "
                     "cosine schedule"),
              std::string::npos)
        << e;
    EXPECT_NE(e.find("(got " + std::to_string(steps) + ")"), std::string::npos) << e;
  }
  EXPECT_EQ(config_error("tiny-transformer", [](json&) {}), "OK");
  // The evaluator has no diffusion: its train_steps is not the schedule's.
  EXPECT_EQ(config_error("tiny-evaluator", [](json& c) { c["train_steps"] = 500; }), "OK");
}

TEST(ModelDesc, SizesHaveOneSource) {
  EXPECT_EQ(motion::kFeatures, kMotionFeatures);
  EXPECT_EQ(motion::kJoints, kJoints);
  EXPECT_EQ(kPairFeatures, 2 * kMotionFeatures);
  EXPECT_EQ(diff::kMaxFrames, kMaxFrames);
  EXPECT_EQ(ModelConfig{}.clip_width, kCondWidth);
  EXPECT_EQ(ModelConfig{}.motion_dim, kMotionFeatures);
  EXPECT_EQ(ModelConfig{}.train_steps, kTrainSteps);
  EXPECT_THROW(diff::check_frames(kMaxFrames + 1), Error);
  EXPECT_NO_THROW(diff::check_frames(kMaxFrames));
}

// A model file with one tensor of a block removed from its header (its bytes stay).
std::vector<uint8_t> without(const std::vector<uint8_t>& bytes, const std::string& name) {
  return test::edit_header(bytes, [&](json& h) { EXPECT_EQ(h.erase(name), 1u) << name; });
}

using test::load_error;

TEST(ModelDesc, MissingBlockTensorsAreRefusedAtLoadByName) {
  const struct {
    const char* preset;
    const char* tensor;
  } cases[] = {
      {"tiny-rwkv", "decoder.net.blocks.1.att.time_decay_w2"},
      {"tiny-mamba", "decoder.net.blocks.0.mixer.A_b_log"},
      {"tiny-intergen", "decoder.net.blocks.1.ca_block.xf_norm.emb_layers.1.bias"},
  };
  for (const auto& k : cases) {
    std::vector<uint8_t> good = make_synthetic(k.preset, 1);
    EXPECT_EQ(load_error(good), "OK") << k.preset;
    const std::string e = load_error(without(good, k.tensor));
    EXPECT_EQ(e.rfind(std::string("m.safetensors: tensor '") + k.tensor + "' is missing", 0), 0u)
        << e;
  }
}

}  // namespace
}  // namespace tmo
