// The mixer conformance folders made by tools/reference/make_mixer_checkpoints.py have the
// layout and shapes of ../shared/golden/<model>/ and the configuration their name promises.
#include <nlohmann/json.hpp>

#include <fstream>

#include "graph/npy.h"
#include "support/mixer_data.h"
#include "support/support.h"

using namespace tmo;

class MixerGolden : public ::testing::TestWithParam<std::string> {};

TEST_P(MixerGolden, LayoutAndConfiguration) {
  const std::string name = GetParam();
  TMO_REQUIRE_MIXER_GOLDEN(dir, name);
  nlohmann::json meta = nlohmann::json::parse(std::ifstream(dir + "/meta.json"));
  const bool rwkv = name.rfind("rwkv", 0) == 0;
  EXPECT_EQ(meta["mixer"], rwkv ? "rwkv" : "mamba");
  EXPECT_EQ(meta["direction"], name.find("causal") != std::string::npos ? "causal" : "bi");
  EXPECT_EQ(meta["shift"], name == "rwkv-shift2" ? 2 : 1);
  EXPECT_EQ(meta["lpa"], name.find("nolpa") != std::string::npos ? 0 : 1);
  const int64_t T = meta["frames"], B = meta["prompts"].size();
  ASSERT_EQ(meta["timestep_map"].size(), 50u);

  NpyArray tokens = read_npy(dir + "/tokens.npy");
  ASSERT_EQ(tokens.shape, (std::vector<int64_t>{B, 77}));
  for (int64_t b = 0; b < B; ++b) EXPECT_EQ(tokens.i32[b * 77], 49406);  // SOT
  NpyArray t = read_npy(dir + "/t.npy");
  ASSERT_EQ(t.shape, (std::vector<int64_t>{B}));
  for (int32_t v : t.i32) EXPECT_TRUE(v >= 0 && v < 1000);
  EXPECT_EQ(read_npy(dir + "/cond.npy").shape, (std::vector<int64_t>{B, 768}));
  std::vector<std::vector<float>> motion;
  for (const char* f : {"x_t", "noise", "denoise_cond", "denoise_cfg", "sample"}) {
    NpyArray a = read_npy(dir + "/" + f + ".npy");
    EXPECT_EQ(a.shape, (std::vector<int64_t>{B, T, 524})) << f;
    motion.push_back(a.f32);
  }
  // CFG 3.5 moves the prediction away from the conditional one; the sample is not the noise.
  EXPECT_GT(test::rel_err(motion[3], motion[2]), 1e-3);
  EXPECT_GT(test::rel_err(motion[4], motion[1]), 1e-2);
  std::ifstream ck(dir + "/" + name + ".ckpt.gz", std::ios::binary);
  unsigned char magic[2] = {0, 0};
  ck.read(reinterpret_cast<char*>(magic), 2);
  EXPECT_TRUE(magic[0] == 0x1f && magic[1] == 0x8b) << "checkpoint is not gzip";
}

INSTANTIATE_TEST_SUITE_P(Reference, MixerGolden, ::testing::ValuesIn(test::mixer_golden_names()),
                         [](const auto& info) {
                           std::string n = info.param;
                           for (char& c : n)
                             if (c == '-') c = '_';
                           return n;
                         });
