// The engine against what the official PyTorch code computes (../shared/golden): text
// conditions, one network call (conditional and CFG), and the full DDIM sample — for
// TIMotion (LPA), InterGen, and the RWKV and Mamba mixers. float32 within 1e-4 relative (of
// the largest magnitude); bf16 within a stated, looser bound.
#include <nlohmann/json.hpp>

#include <cstring>
#include <fstream>

#include "diffusion/sampler.h"
#include "models/text_encoder.h"
#include "support/mixer_data.h"
#include "support/support.h"

using namespace tmo;

namespace {

constexpr double kTol = 1e-4;

struct Golden {
  std::string dir;
  std::shared_ptr<const ModelFile> model;
  nlohmann::json meta;
  NpyArray tokens, cond, x_t, t, den_cond, den_cfg, noise, sample;
  int64_t B = 0, T = 0;
};

Golden load(const std::string& name, const std::string& dir, const std::string& dtype = "f32") {
  Golden g;
  g.dir = dir;
  std::string path = test::convert_folder(dir, name, dtype);
  if (path.empty()) return g;
  g.model = ModelFile::open(path);
  std::ifstream f(dir + "/meta.json");
  g.meta = nlohmann::json::parse(f);
  g.tokens = read_npy(dir + "/tokens.npy");
  g.cond = read_npy(dir + "/cond.npy");
  g.x_t = read_npy(dir + "/x_t.npy");
  g.t = read_npy(dir + "/t.npy");
  g.den_cond = read_npy(dir + "/denoise_cond.npy");
  g.den_cfg = read_npy(dir + "/denoise_cfg.npy");
  g.noise = read_npy(dir + "/noise.npy");
  g.sample = read_npy(dir + "/sample.npy");
  g.B = g.x_t.shape[0];
  g.T = g.x_t.shape[1];
  return g;
}

// net(x, t, cond) for all B items, as one batch.
std::vector<float> denoise(Golden& g, const g::CompileOptions& opt = {}) {
  const int64_t B = g.B, T = g.T, F = 524, W = g.model->config().clip_width;
  Denoiser net(g.model, B, T, opt);
  const size_t n = size_t(B * T * F);
  std::memcpy(net.x(), g.x_t.f32.data(), n * 4);
  std::memcpy(net.cond(), g.cond.f32.data(), size_t(B * W) * 4);
  net.set_timesteps(g.t.i32.data());
  net.run();
  std::vector<float> y(n);
  net.read(y.data());
  return y;
}

// The guided prediction s * net(x, t, cond) + (1 - s) * net(x, t, 0) through the sampler's
// own Sampler::predict_x0, one item at a time (it takes one t for its batch; the golden items
// have their own). kernel: the matrix-product kernel the network was compiled with.
std::vector<float> guided(Golden& g, const g::CompileOptions& opt = {},
                          std::string* kernel = nullptr) {
  const int64_t T = g.T, F = 524, W = g.model->config().clip_width;
  diff::Sampler s(g.model, 1, T, 50, true, opt);
  std::vector<float> y(size_t(g.B * T * F));
  for (int64_t b = 0; b < g.B; ++b) {
    float* c = s.net().cond();  // the conditional half, then the unconditional (zeros)
    std::memcpy(c, g.cond.f32.data() + b * W, size_t(W) * 4);
    std::memset(c + W, 0, size_t(W) * 4);
    s.predict_x0(g.x_t.f32.data() + b * T * F, g.t.i32[size_t(b)], g.meta["cfg"].get<double>(),
                 y.data() + b * T * F);
  }
  if (kernel) *kernel = s.net().program().matmul_kernel();
  return y;
}

// The full DDIM sample (50 steps, the set's CFG) from the golden text condition and noise.
std::vector<float> ddim_sample(const Golden& g) {
  diff::Sampler s(g.model, g.B, g.T, 50, true);
  diff::SampleOptions o;
  o.cfg = g.meta.at("cfg").get<double>();
  std::vector<float> out(g.noise.f32.size());
  EXPECT_TRUE(s.sample(g.cond.f32.data(), g.noise.f32.data(), out.data(), o));
  return out;
}

// Skips the test when the golden set `name` is absent (dir: its folder); else loads it into g,
// failing the test when it does not convert.
#define TMO_LOAD_GOLDEN(g, dir, name) \
  TMO_REQUIRE_GOLDEN(dir, name);      \
  Golden g = load(name, dir);         \
  ASSERT_TRUE(g.model)

class GoldenTest : public ::testing::TestWithParam<std::string> {};

TEST_P(GoldenTest, TextCondition) {
  TMO_LOAD_GOLDEN(g, dir, GetParam());
  TextEncoder enc(g.model, g.B);
  std::vector<float> c = enc.encode_ids(g.tokens.i32, g.B);
  double e = test::rel_err(c, g.cond.f32);
  RecordProperty("rel_err", std::to_string(e));
  EXPECT_LT(e, kTol);
}

TEST_P(GoldenTest, DenoiseConditional) {
  TMO_LOAD_GOLDEN(g, dir, GetParam());
  EXPECT_LT(test::rel_err(denoise(g), g.den_cond.f32), kTol);
}

TEST_P(GoldenTest, DenoiseCfg) {
  TMO_LOAD_GOLDEN(g, dir, GetParam());
  EXPECT_LT(test::rel_err(guided(g), g.den_cfg.f32), kTol);
}

TEST_P(GoldenTest, FullSampleFromGoldenCond) {
  TMO_LOAD_GOLDEN(g, dir, GetParam());
  EXPECT_LT(test::rel_err(ddim_sample(g), g.sample.f32), kTol);
}

// Text, network and sampler together, through the CLI as a user runs it.
TEST_P(GoldenTest, GenerateRawEndToEnd) {
  TMO_REQUIRE_GOLDEN(dir, GetParam());
  std::string model = test::converted_golden(GetParam());
  ASSERT_FALSE(model.empty());
  std::ifstream f(dir + "/meta.json");
  nlohmann::json meta = nlohmann::json::parse(f);
  std::string cmd = test::shell_quote(test::timotion_exe()) + " generate --model " +
                    test::shell_quote(model) + " --noise " + test::shell_quote(dir + "/noise.npy") +
                    " --raw --steps 50 --cfg " + std::to_string(meta["cfg"].get<double>());
  for (auto& p : meta["prompts"]) cmd += " --text " + test::shell_quote(p.get<std::string>());
  std::string out = test::temp_dir() + "/sample.npy";
  test::RunResult r = test::run(cmd + " --out " + test::shell_quote(out));
  ASSERT_EQ(r.code, 0) << r.err;
  NpyArray got = read_npy(out), want = read_npy(dir + "/sample.npy");
  ASSERT_EQ(got.shape, want.shape);
  EXPECT_LT(test::rel_err(got.f32, want.f32), kTol);
}

// bf16 matrix products: inputs and weights rounded to 8 significant bits (relative error
// <= 2^-8 each), float32 accumulation; with AVX512-BF16 also attention's q, k, v and softmax
// weights. Random rounding errors average out over K (<= 3072), so one layer carries about 2^-8
// relative error and the network about 2^-8 * sqrt(depth): we hold it to 3e-2 of the largest
// magnitude (measured 0.7e-2 to 1.5e-2), ~100x looser than float32, and still far below the signal
// (a broken kernel gives O(1)).
TEST_P(GoldenTest, DenoiseBf16WithinBound) {
  TMO_LOAD_GOLDEN(g, dir, GetParam());
  g::CompileOptions o;
  o.wtype = k::WType::bf16;
  std::string kernel;
  double e = test::rel_err(guided(g, o, &kernel), g.den_cfg.f32);
  EXPECT_LT(e, 3e-2);
  // it really ran in bf16: a bf16 kernel (AMX, AVX512-BF16 or the rounded f32 one), and an
  // error above float32's own
  EXPECT_NE(kernel.find("bf16"), std::string::npos) << kernel;
  EXPECT_GT(e, 10 * test::rel_err(guided(g), g.den_cfg.f32));
}

INSTANTIATE_TEST_SUITE_P(All, GoldenTest,
                         ::testing::Values("timotion-lpa", "intergen", "rwkv", "mamba"),
                         tmo::test::param_name);

// DPM-Solver++(2M) (samplers.md), K = 10, 15, 27: the official network's samples from the
// same noise, text condition (cond.npy) and CFG as sample.npy. float32 within 1e-4; bf16 within
// the network call's bf16 bound above (3e-2 of the largest magnitude), which the whole
// few-step sample keeps (measured: see RecordProperty "bf16_rel_err").
class DpmGoldenTest : public ::testing::TestWithParam<int> {};

TEST_P(DpmGoldenTest, FullSampleFromGoldenCond) {
  TMO_LOAD_GOLDEN(g, dir, "timotion-lpa");
  const int K = GetParam();
  NpyArray want = read_npy(dir + "/sample_dpmpp2m_" + std::to_string(K) + ".npy");
  ASSERT_EQ(want.shape, g.noise.shape);
  diff::SampleOptions o;
  o.cfg = g.meta["cfg"].get<double>();
  std::vector<float> out(g.noise.f32.size());
  for (bool bf16 : {false, true}) {
    g::CompileOptions co;
    if (bf16) co.wtype = k::WType::bf16;
    diff::Sampler s(g.model, g.B, g.T, K, true, co, diff::SamplerKind::dpmpp_2m);
    ASSERT_EQ(s.network_calls(), K + 1);
    ASSERT_TRUE(s.sample(g.cond.f32.data(), g.noise.f32.data(), out.data(), o));
    const double e = test::rel_err(out, want.f32);
    RecordProperty(bf16 ? "bf16_rel_err" : "rel_err", std::to_string(e));
    if (bf16) {
      EXPECT_LT(e, 3e-2);
      EXPECT_GT(e, 0.0);  // it really ran in bf16
    } else {
      EXPECT_LT(e, kTol);
      // and it is not DDIM's sample (about 2 % away on these weights, samplers.md)
      EXPECT_GT(test::rel_err(out, g.sample.f32), 1e-3);
    }
  }
}

// Through the CLI: generate --raw --noise --cond --sampler dpmpp-2m --steps K.
TEST_P(DpmGoldenTest, GenerateRawEndToEnd) {
  TMO_REQUIRE_GOLDEN(dir, "timotion-lpa");
  std::string model = test::converted_golden("timotion-lpa");
  ASSERT_FALSE(model.empty());
  std::ifstream f(dir + "/meta.json");
  nlohmann::json meta = nlohmann::json::parse(f);
  const int K = GetParam();
  std::string out = test::temp_dir() + "/sample.npy";
  std::string cmd = test::shell_quote(test::timotion_exe()) + " generate --model " +
                    test::shell_quote(model) + " --noise " + test::shell_quote(dir + "/noise.npy") +
                    " --cond " + test::shell_quote(dir + "/cond.npy") +
                    " --raw --sampler dpmpp-2m --steps " + std::to_string(K) + " --cfg " +
                    std::to_string(meta["cfg"].get<double>()) + " --out " + test::shell_quote(out);
  test::RunResult r = test::run(cmd);
  ASSERT_EQ(r.code, 0) << r.err;
  NpyArray got = read_npy(out);
  NpyArray want = read_npy(dir + "/sample_dpmpp2m_" + std::to_string(K) + ".npy");
  ASSERT_EQ(got.shape, want.shape);
  EXPECT_LT(test::rel_err(got.f32, want.f32), kTol);
}

// The PyTorch reference's DPM-Solver++(2M) (tools/reference/, written from samplers.md) against
// the same files: two independent readings of the definition meet the official samples.
TEST(DpmGoldenReference, PyTorchReferenceMatches) {
  TMO_REQUIRE_GOLDEN(dir, "timotion-lpa");
  TMO_REQUIRE_TORCH();
  test::RunResult r =
      test::run("/usr/bin/python3 " +
                test::shell_quote(test::source_dir() + "/tools/reference/check_golden.py") +
                " --dpm-only --dirs " + test::shell_quote(dir));
  EXPECT_EQ(r.code, 0) << r.out << r.err;
  EXPECT_NE(r.out.find("dpmpp2m_27"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("PASS"), std::string::npos) << r.out;
}

INSTANTIATE_TEST_SUITE_P(TimotionLpa, DpmGoldenTest, ::testing::Values(10, 15, 27),
                         [](const auto& info) { return "K" + std::to_string(info.param); });

// What ../shared/golden does not cover (causal variants, shift 2, no LPA), recorded from this
// project's PyTorch reference (tools/reference/, itself checked against the goldens): the
// network call with CFG and the full sample.
class MixerReferenceTest : public ::testing::TestWithParam<std::string> {};

TEST_P(MixerReferenceTest, DenoiseCfgAndSample) {
  TMO_REQUIRE_MIXER_GOLDEN(dir, GetParam());
  Golden g = load("ref-" + GetParam(), dir);
  ASSERT_TRUE(g.model);
  TextEncoder enc(g.model, g.B);
  EXPECT_LT(test::rel_err(enc.encode_ids(g.tokens.i32, g.B), g.cond.f32), kTol);
  EXPECT_LT(test::rel_err(denoise(g), g.den_cond.f32), kTol);
  EXPECT_LT(test::rel_err(guided(g), g.den_cfg.f32), kTol);
  EXPECT_LT(test::rel_err(ddim_sample(g), g.sample.f32), kTol);
}

INSTANTIATE_TEST_SUITE_P(Reference, MixerReferenceTest,
                         ::testing::ValuesIn(test::mixer_golden_names()), tmo::test::param_name);

}  // namespace
