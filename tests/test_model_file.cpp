// The model file: safetensors validation, expected tensors vs the golden state dicts, the
// converter (tools/convert_checkpoint.py) and synthetic presets.
#include <gtest/gtest.h>
#include <sys/stat.h>

#include <cmath>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <functional>
#include <map>
#include <sstream>

#include <nlohmann/json.hpp>

#include "graph/safetensors.h"
#include "models/model_file.h"
#include "models/synthetic.h"
#include "models/tokenizer.h"
#include "support/small_model.h"
#include "support/support.h"

namespace tmo {
namespace {

using json = nlohmann::json;
using Shapes = std::map<std::string, std::vector<int64_t>>;
const char* kGoldens[] = {"timotion-lpa", "intergen", "rwkv", "mamba"};

json read_json(const std::string& path) {
  std::vector<uint8_t> b = read_file(path);
  return json::parse(b.begin(), b.end());
}

// state_dict_keys.txt: "model.<name>\t[a, b]\tfloat32" per line -> name (without "model.") -> shape
Shapes golden_keys(const std::string& dir) {
  Shapes r;
  std::ifstream f(dir + "/state_dict_keys.txt");
  std::string line;
  while (std::getline(f, line)) {
    std::istringstream ls(line);
    std::string name, shape, dtype;
    std::getline(ls, name, '\t');
    std::getline(ls, shape, '\t');
    std::getline(ls, dtype, '\t');
    EXPECT_EQ(dtype, "float32") << line;
    EXPECT_EQ(name.rfind("model.", 0), 0u) << line;
    r[name.substr(6)] = json::parse(shape).get<std::vector<int64_t>>();
  }
  return r;
}

// The configuration a golden folder's meta.json describes.
ModelConfig golden_config(const json& meta) {
  ModelConfig c;
  c.arch = parse_arch(meta.value("arch", std::string("timotion")), "meta");
  c.mixer = parse_mixer(meta.value("mixer", std::string("transformer")), "meta");
  c.direction = parse_direction(meta.value("direction", std::string("bi")), "meta");
  c.latent_dim = meta["latent"];
  c.num_layers = meta["layers"];
  c.ff_size = meta["ff"];
  c.lpa = c.arch == Arch::timotion && meta["lpa"].get<int>() != 0;
  c.clip_layers = meta["clip_layers"];
  c.num_heads = c.mixer == Mixer::transformer ? meta["heads"].get<int64_t>()
                : c.mixer == Mixer::rwkv      ? c.width() / 64
                                              : 0;
  if (c.mixer == Mixer::mamba) c.dt_rank = (c.width() + 15) / 16;
  return c;
}

Shapes to_map(const std::vector<TensorSpec>& v) {
  Shapes r;
  for (const auto& s : v) EXPECT_TRUE(r.emplace(s.name, s.shape).second) << "twice: " << s.name;
  return r;
}

TEST(ModelFile, ExpectedTensorsAreTheGoldenStateDicts) {
  for (const char* g : kGoldens) {
    TMO_REQUIRE_GOLDEN(dir, g);
    ModelConfig c = golden_config(read_json(dir + "/meta.json"));
    validate_config(c, g);
    Shapes want = golden_keys(dir), got = to_map(expected_tensors(c));
    EXPECT_EQ(got.size(), want.size()) << g;
    for (const auto& [k, s] : want) {
      auto it = got.find(k);
      ASSERT_NE(it, got.end()) << g << ": expected_tensors lacks " << k;
      EXPECT_EQ(it->second, s) << g << ": " << k;
    }
    for (const auto& [k, s] : got) EXPECT_TRUE(want.count(k)) << g << ": extra " << k;
  }
}

int64_t denoiser_params(const ModelConfig& c) {
  int64_t n = 0;
  for (const auto& s : expected_tensors(c)) {
    bool pe = s.name.size() > 3 && s.name.compare(s.name.size() - 3, 3, ".pe") == 0;
    if (s.name.rfind("decoder.net.", 0) != 0 || pe) continue;
    int64_t k = 1;
    for (int64_t d : s.shape) k *= d;
    n += k;
  }
  return n;
}

TEST(ModelFile, FullSizePresetsHaveThePublishedSizes) {
  // official-models.md: 66.27 M; mixers.md: rwkv about 127 M, mamba about 96 M.
  EXPECT_EQ(denoiser_params(preset_config("transformer")), 66273030);
  EXPECT_NEAR(denoiser_params(preset_config("rwkv")) / 1e6, 127, 1.0);
  EXPECT_NEAR(denoiser_params(preset_config("mamba")) / 1e6, 96, 1.0);
  ModelConfig ig = preset_config("intergen");
  EXPECT_EQ(ig.latent_dim, 1024);
  EXPECT_EQ(ig.num_heads, 8);
  EXPECT_FALSE(ig.lpa);
}

TEST(ModelFile, ConfigJsonRoundTripsAndNamesBadFields) {
  ModelConfig c = preset_config("tiny-rwkv-causal");
  ModelConfig d = config_from_json(config_to_json(c), "x");
  EXPECT_EQ(config_to_json(d), config_to_json(c));
  EXPECT_EQ(d.direction, Direction::causal);
  json j = json::parse(config_to_json(c));
  auto err = [&](json k) {
    try {
      config_from_json(k.dump(), "m.safetensors");
    } catch (const Error& e) {
      return std::string(e.what());
    }
    return std::string("no error");
  };
  for (const char* f : {"latent_dim", "arch", "lpa", "default_cfg", "clip_vocab", "source"}) {
    json k = j;
    k.erase(f);
    EXPECT_EQ(err(k), std::string("m.safetensors: config field '") + f + "' is missing");
  }
  const struct {
    const char* field;
    json value;
    const char* message;  // a part of the error
  } bad[] = {{"latent_dim", -3, "'latent_dim'"},
             {"latent_dim", "64", "'latent_dim' must be an integer"},
             {"num_heads", 3, "'num_heads'"},
             {"mixer", "lstm", "'mixer'"},
             {"lpa", 1, "'lpa' must be true or false"}};
  for (const auto& b : bad) {
    json k = j;
    k[b.field] = b.value;
    EXPECT_NE(err(k).find(b.message), std::string::npos) << err(k);
  }
  EXPECT_NE(err(json::array()).find("not a JSON object"), std::string::npos);
}

// --- converted golden checkpoints -------------------------------------------------------

TEST(ModelFile, ConvertedGoldensInspectAsTheirMeta) {
  TMO_REQUIRE_TORCH();
  for (const char* g : kGoldens) {
    TMO_REQUIRE_GOLDEN(dir, g);
    std::string m = test::converted_golden(g);
    ASSERT_FALSE(m.empty());
    json meta = read_json(dir + "/meta.json");
    test::RunResult r = test::run(test::shell_quote(test::timotion_exe()) + " inspect --json " +
                                  test::shell_quote(m));
    ASSERT_EQ(r.code, 0) << r.err;
    json j = json::parse(r.out);
    EXPECT_EQ(j["arch"], meta.value("arch", std::string("timotion"))) << g;
    EXPECT_EQ(j["mixer"], meta.value("mixer", std::string("transformer"))) << g;
    EXPECT_EQ(j["latent_dim"], meta["latent"]) << g;
    EXPECT_EQ(j["num_layers"], meta["layers"]) << g;
    EXPECT_EQ(j["ff_size"], meta["ff"]) << g;
    EXPECT_EQ(j["clip_layers"], meta["clip_layers"]) << g;
    EXPECT_EQ(j["parameters"], meta["params_denoiser"]) << g;
    EXPECT_EQ(j["vocab_size"], 49408) << g;
    EXPECT_EQ(j["dtype"], "f32") << g;
    EXPECT_EQ(j["synthetic"], false) << g;
    // InterGen has no LPA branch (its meta.json says lpa 1, but its state dict has no LPA keys).
    if (j["arch"] == "timotion") {
      EXPECT_EQ(j["lpa"], meta["lpa"].get<int>() != 0) << g;
    }
    if (meta.contains("heads")) {
      EXPECT_EQ(j["num_heads"], meta["heads"]) << g;
    }
    if (meta.contains("direction")) {
      EXPECT_EQ(j["direction"], meta["direction"]) << g;
    }
    if (meta.contains("shift")) {
      EXPECT_EQ(j["shift"], meta["shift"]) << g;
    }
    EXPECT_TRUE(r.err.find("random weights") == std::string::npos) << r.err;

    auto f = ModelFile::open(m);
    Shapes want = golden_keys(dir);
    EXPECT_EQ(f->names().size(), want.size()) << g;
    for (const auto& [k, s] : want) {
      ASSERT_TRUE(f->has(k)) << g << ": " << k;
      EXPECT_EQ(f->shape(k), s) << g << ": " << k;
    }
    EXPECT_EQ(f->denoiser_parameters(), meta["params_denoiser"].get<int64_t>());
  }
}

TEST(ModelFile, ConvertedTensorsAreTheCheckpointsBitForBit) {
  TMO_REQUIRE_TORCH();
  TMO_REQUIRE_GOLDEN(dir, "rwkv");
  std::string m = test::converted_golden("rwkv");
  ASSERT_FALSE(m.empty());
  auto f = ModelFile::open(m);
  // Dump a few tensors straight from the checkpoint with torch, compare bits.
  std::string tmp = test::temp_dir();
  const char* names[] = {"decoder.net.blocks.1.att.time_maa_w2", "token_embedding.weight",
                         "decoder.net.sequence_pos_encoder.pe", "clip_ln.bias",
                         "decoder.net.blocks.0.conv.blocks.0.conv1.weight"};
  std::string py =
      "import torch,numpy,gzip,io,sys\n"
      "sd=torch.load(io.BytesIO(gzip.open(sys.argv[1]).read()),map_location='cpu')"
      "['state_dict']\n";
  int i = 0;
  for (const char* n : names)
    py += "numpy.save('" + tmp + "/" + std::to_string(i++) + ".npy',sd['model." + n +
          "'].numpy().reshape(-1))\n";
  { std::ofstream(tmp + "/dump.py") << py; }
  test::RunResult r = test::run("/usr/bin/python3 " + test::shell_quote(tmp + "/dump.py") + " " +
                                test::shell_quote(dir + "/timotion-rwkv.ckpt.gz"));
  ASSERT_EQ(r.code, 0) << r.err;
  i = 0;
  for (const char* n : names) {
    NpyArray a = read_npy(tmp + "/" + std::to_string(i++) + ".npy");
    ASSERT_EQ(a.numel(), f->numel(n)) << n;
    EXPECT_EQ(std::memcmp(a.f32.data(), f->f32(n), a.f32.size() * 4), 0) << n;
  }
  // Merges and statistics.
  std::string s = test::shared_dir();
  EXPECT_EQ(f->merges(), read_clip_merges_gz(s + "/data/clip/bpe_simple_vocab_16e6.txt.gz"));
  EXPECT_EQ(count_merges(f->merges()), 48894);
  EXPECT_EQ(f->merges().substr(0, 8), "i n\nt h\n");
  NpyArray mean = read_npy(s + "/data/interhuman/global_mean.npy");
  NpyArray sd = read_npy(s + "/data/interhuman/global_std.npy");
  EXPECT_EQ(f->mean(), mean.f32);
  EXPECT_EQ(f->std(), sd.f32);
}

// bf16 by round-to-nearest-even of the float32 bits, written independently of the library.
float ref_bf16(float x) {
  uint32_t u;
  std::memcpy(&u, &x, 4);
  uint32_t lsb = (u >> 16) & 1;
  u = (u + 0x7fff + lsb) & 0xffff0000u;
  float r;
  std::memcpy(&r, &u, 4);
  return r;
}

TEST(ModelFile, HalfPrecisionConversionsRoundTheFloat32Ones) {
  TMO_REQUIRE_TORCH();
  TMO_REQUIRE_GOLDEN(dir, "mamba");
  std::string m32 = test::converted_golden("mamba", "f32");
  std::string mb = test::converted_golden("mamba", "bf16");
  std::string mh = test::converted_golden("mamba", "f16");
  ASSERT_FALSE(m32.empty() || mb.empty() || mh.empty());
  auto a = ModelFile::open(m32), b = ModelFile::open(mb), h = ModelFile::open(mh);
  EXPECT_EQ(b->storage_dtype(), "bf16");
  EXPECT_EQ(h->storage_dtype(), "f16");
  ASSERT_EQ(a->names(), b->names());
  int64_t checked = 0;
  for (const std::string& n : a->names()) {
    const float *x = a->f32(n), *y = b->f32(n), *z = h->f32(n);
    for (int64_t i = 0; i < a->numel(n); ++i, ++checked) {
      ASSERT_EQ(ref_bf16(x[i]), y[i]) << n << "[" << i << "] = " << x[i];
      // f16: 11 significant bits in the normal range, absolute 2^-25 below it.
      ASSERT_LE(std::fabs(z[i] - x[i]), std::max(std::fabs(x[i]) * 0x1p-11f, 0x1p-25f))
          << n << "[" << i << "]";
    }
  }
  EXPECT_GT(checked, 1000000);
  EXPECT_EQ(a->mean(), b->mean());  // statistics stay float32
}

TEST(ModelFile, Float16DecodingIsExact) {
  EXPECT_EQ(f16_to_f32(0x3c00), 1.0f);
  EXPECT_EQ(f16_to_f32(0xc000), -2.0f);
  EXPECT_EQ(f16_to_f32(0x7bff), 65504.0f);
  EXPECT_EQ(f16_to_f32(0x0001), 0x1p-24f);  // smallest subnormal
  EXPECT_EQ(f16_to_f32(0x03ff), 1023 * 0x1p-24f);
  EXPECT_EQ(f16_to_f32(0x0400), 0x1p-14f);
  EXPECT_TRUE(std::isinf(f16_to_f32(0x7c00)));
  EXPECT_TRUE(std::isnan(f16_to_f32(0x7e00)));
  EXPECT_TRUE(std::signbit(f16_to_f32(0x8000)));
  EXPECT_EQ(bf16_to_f32(f32_to_bf16(1.00390625f)), 1.0f);       // tie -> even
  EXPECT_EQ(bf16_to_f32(f32_to_bf16(1.01171875f)), 1.015625f);  // tie -> even (up)
  EXPECT_TRUE(std::isnan(bf16_to_f32(f32_to_bf16(NAN))));
}

// --- synthetic presets ------------------------------------------------------------------

TEST(ModelFile, EveryTinyPresetMakesALoadableModel) {
  for (const std::string& p : preset_names()) {
    if (p.rfind("tiny-", 0) != 0) continue;
    std::vector<uint8_t> bytes = make_synthetic(p, 7, "");
    auto m = ModelFile::from_memory(bytes, p);
    const ModelConfig& c = m->config();
    EXPECT_TRUE(c.synthetic);
    EXPECT_EQ(c.source, p);
    EXPECT_EQ(c.latent_dim, 64);
    EXPECT_EQ(c.num_layers, 2);
    EXPECT_EQ(c.clip_layers, c.arch == Arch::evaluator ? 0 : 1);  // the evaluator has no CLIP tower
    EXPECT_EQ(m->vocab_size(), 514);
    EXPECT_EQ(m->merges(), "");
    EXPECT_EQ(m->storage_dtype(), "f32");
    EXPECT_NE(synthetic_notice(*m).find("random weights (synthetic preset " + p + ")"),
              std::string::npos);
    EXPECT_EQ(c.lpa, p != "tiny-transformer-nolpa" && p != "tiny-intergen" && p != "tiny-evaluator")
        << p;
    if (p.find("causal") != std::string::npos) {
      EXPECT_EQ(c.direction, Direction::causal);
    }
    for (const std::string& n : m->names()) {
      const float* x = m->f32(n);
      double mx = 0;
      for (int64_t i = 0; i < m->numel(n); ++i) {
        ASSERT_TRUE(std::isfinite(x[i])) << p << ": " << n;
        mx = std::max(mx, std::fabs(double(x[i])));
      }
      bool zero_ok =
          n.find(".bias") != std::string::npos &&
          (n.find("ln_") != std::string::npos || n.find("norm") != std::string::npos ||
           n.find("clip_ln") != std::string::npos || n.find("_ln.") != std::string::npos);
      if (!zero_ok) {
        EXPECT_GT(mx, 0) << p << ": " << n << " is all zero";
      }
    }
    EXPECT_EQ(m->mean().size(), c.arch == Arch::evaluator ? 0u : 262u) << p;
    for (float v : m->mean()) ASSERT_EQ(v, 0.f);
    for (float v : m->std()) ASSERT_EQ(v, 1.f);
    if (c.mixer == Mixer::mamba) {
      // softplus(dt_proj.bias) in [1e-3, 1e-1]; A = -(1..16)
      const float* b = m->f32("decoder.net.blocks.0.mixer.dt_proj.bias");
      for (int64_t i = 0; i < m->numel("decoder.net.blocks.0.mixer.dt_proj.bias"); ++i) {
        double dt = std::log1p(std::exp(double(b[i])));
        ASSERT_GE(dt, 0.999e-3);
        ASSERT_LE(dt, 1.001e-1);
      }
      EXPECT_FLOAT_EQ(m->f32("decoder.net.blocks.1.mixer.A_log")[15], std::log(16.f));
    }
  }
}

TEST(ModelFile, SyntheticIsSeededAndHasTheOfficialPe) {
  std::vector<uint8_t> a = make_synthetic("tiny-transformer", 1, "");
  std::vector<uint8_t> b = make_synthetic("tiny-transformer", 1, "");
  std::vector<uint8_t> c = make_synthetic("tiny-transformer", 2, "");
  EXPECT_EQ(a, b);
  EXPECT_NE(a, c);
  auto m = ModelFile::from_memory(a, "a");
  const float* pe = m->f32("decoder.net.sequence_pos_encoder.pe");
  std::vector<float> t = sinusoidal_table(5000, 64);
  EXPECT_EQ(std::memcmp(pe, t.data(), t.size() * 4), 0);
  EXPECT_EQ(pe[0], 0.f);
  EXPECT_EQ(pe[1], 1.f);
  EXPECT_NEAR(pe[64 * 7 + 2 * 3], std::sin(7 * std::exp(6 * -std::log(10000.0) / 64)), 1e-6);
  // The checkpoints' pe buffers were made by the official code in float32.
  TMO_REQUIRE_TORCH();
  TMO_REQUIRE_GOLDEN(dir, "timotion-lpa");
  std::string g = test::converted_golden("timotion-lpa");
  ASSERT_FALSE(g.empty());
  auto o = ModelFile::open(g);
  // Our table is sin/cos (correctly rounded) of float32 arguments p * d_i with d_i the correctly
  // rounded expf; torch's vectorised expf is off by one ulp for some i, and p (up to 4999)
  // scales that into the argument: |delta| <= p * ulp(d_i) <= 4999 * 2^-24 < 3e-4. Rows
  // p < 64 must agree to float32 rounding.
  for (const char* n : {"decoder.net.sequence_pos_encoder.pe",
                        "decoder.net.embed_timestep.sequence_pos_encoder.pe"}) {
    const float* g = o->f32(n);
    for (int64_t i = 0; i < 5000 * 64; ++i) {
      double tol = i < 64 * 64 ? 2.4e-7 : 3e-4;
      ASSERT_NEAR(g[i], t[i], tol) << n << " row " << i / 64 << " column " << i % 64;
    }
  }
}

TEST(ModelFile, FullSizePresetThroughTheCli) {
  std::string out = test::temp_dir() + "/transformer.safetensors";
  test::RunResult r =
      test::run(test::shell_quote(test::timotion_exe()) +
                " make-model --preset transformer --seed 3 --out " + test::shell_quote(out));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("random weights (synthetic preset transformer)"), std::string::npos)
      << r.err;
  auto m = ModelFile::open(out);
  EXPECT_EQ(m->config().num_layers, 5);
  EXPECT_EQ(m->config().num_heads, 16);
  EXPECT_EQ(m->config().clip_layers, 12);
  EXPECT_EQ(m->denoiser_parameters(), 66273030);
  EXPECT_EQ(m->vocab_size(), 514);
  r = test::run(test::shell_quote(test::timotion_exe()) + " inspect --json " +
                test::shell_quote(out));
  ASSERT_EQ(r.code, 0) << r.err;
  json j = json::parse(r.out);
  EXPECT_EQ(j["parameters"], 66273030);
  EXPECT_EQ(j["synthetic"], true);
  EXPECT_EQ(j["file_size"], m->file_size());
  EXPECT_NE(r.err.find("note: "), std::string::npos);
}

TEST(ModelFile, SyntheticWithTheClipVocabularyAndStatistics) {
  std::string s = test::shared_dir();
  if (s.empty()) GTEST_SKIP() << "../shared is absent: skipping";
  SyntheticOptions o;
  o.vocab_gz = s + "/data/clip/bpe_simple_vocab_16e6.txt.gz";
  o.mean_npy = s + "/data/interhuman/global_mean.npy";
  o.std_npy = s + "/data/interhuman/global_std.npy";
  auto m = ModelFile::from_memory(make_synthetic("tiny-intergen", 0, o), "ig");
  EXPECT_EQ(m->vocab_size(), 49408);
  EXPECT_EQ(m->shape("token_embedding.weight"), (std::vector<int64_t>{49408, 768}));
  EXPECT_EQ(count_merges(m->merges()), 48894);
  EXPECT_EQ(m->mean(), read_npy(o.mean_npy).f32);
  EXPECT_EQ(m->std(), read_npy(o.std_npy).f32);
  o.std_npy = o.vocab_gz;
  EXPECT_THROW(make_synthetic("tiny-intergen", 0, o), Error);
}

TEST(ModelFile, MakeModelRejectsAnUnknownPreset) {
  std::string out = test::temp_dir() + "/x.safetensors";
  test::RunResult r = test::run(test::shell_quote(test::timotion_exe()) +
                                " make-model --preset huge --out " + test::shell_quote(out));
  EXPECT_EQ(r.code, 2);  // a usage error: the value is not one of the choices
  EXPECT_NE(r.err.find("unknown preset 'huge' (presets: transformer, rwkv"), std::string::npos)
      << r.err;
  EXPECT_FALSE(std::ifstream(out).good());
}

// --- corrupted files --------------------------------------------------------------------

// load_error, edit_header: support/small_model.h.
using test::edit_header;
using test::load_error;

std::vector<uint8_t> edit_config(const std::vector<uint8_t>& bytes,
                                 const std::function<void(json&)>& f) {
  return edit_header(bytes, [&](json& h) {
    json c = json::parse(h["__metadata__"]["config"].get<std::string>());
    f(c);
    h["__metadata__"]["config"] = c.dump();
  });
}

const std::string kW = "decoder.net.blocks.0.ffn.linear1.weight";  // [128, 128] F32

// The file with value `index` of F32 tensor `name` set to v.
std::vector<uint8_t> poke(std::vector<uint8_t> bytes, const std::string& name, size_t index,
                          float v) {
  st::Header h = st::parse(bytes.data(), bytes.size(), "m");
  const st::TensorInfo* t = h.find(name);
  EXPECT_NE(t, nullptr) << name;
  if (t) std::memcpy(bytes.data() + h.data_offset + t->begin + 4 * index, &v, 4);
  return bytes;
}

// The model written again with `merges` as its vocabulary (token_embedding gets zero rows).
std::vector<uint8_t> with_merges(const std::vector<uint8_t>& bytes, const std::string& merges) {
  st::Header h = st::parse(bytes.data(), bytes.size(), "m");
  ModelConfig c = config_from_json(h.metadata.at("config"), "m");
  c.clip_vocab = vocab_rows(count_merges(merges));
  std::vector<st::TensorDecl> decls;
  for (const TensorSpec& s : expected_tensors(c))
    decls.push_back({s.name, st::DType::F32, s.shape});
  decls.push_back({kMergesName, st::DType::U8, {int64_t(merges.size())}});
  decls.push_back({kMeanName, st::DType::F32, {262}});
  decls.push_back({kStdName, st::DType::F32, {262}});
  st::Image img = st::layout(decls, model_metadata(c));
  for (size_t i = 0; i < decls.size(); ++i) {
    const st::TensorInfo* t = h.find(decls[i].name);
    uint8_t* dst = img.bytes.data() + img.offsets[i];
    if (decls[i].name == kMergesName)
      std::memcpy(dst, merges.data(), merges.size());
    else if (t)  // the old bytes (a longer token_embedding keeps zeros in its new rows)
      std::memcpy(dst, bytes.data() + h.data_offset + t->begin, t->end - t->begin);
  }
  return std::move(img.bytes);
}

// tiny-transformer with a narrow text tower and the shortest pe tables: a ~2.7 MB file, so that the
// corruption tests can copy it freely.
std::vector<uint8_t> small_model(const std::string& preset) {
  return make_synthetic(test::small_config(preset), 5, SyntheticOptions{});
}

TEST(ModelFile, CorruptFilesEachGiveTheirOwnError) {
  const std::vector<uint8_t> good = small_model("tiny-transformer");
  ASSERT_EQ(load_error(good), "OK");
  const uint64_t hn = test::header_length(good);
  auto raw = [&](std::string header) {  // a file with this header text and 16 data bytes
    std::vector<uint8_t> r = test::header_bytes(header);
    r.resize(r.size() + 16);
    return r;
  };
  std::vector<uint8_t> past = good;
  past[5] = 1;  // header length 2^40 + ...
  struct Case {
    const char* what;
    std::vector<uint8_t> bytes;
    std::string needle;
  };
  std::vector<Case> cases = {
      {"empty", {}, "m.safetensors: not a safetensors file (0 bytes"},
      {"header length past the end", past, "is past the end of the file"},
      {"bad JSON", raw("{\"a\": [1, 2"), "m.safetensors: header is not valid JSON"},
      {"not an object", raw("[1, 2]   "), "header JSON is not an object"},
      {"deep nesting", raw("{\"a\":" + std::string(5000, '[') + std::string(5000, ']') + "}"),
       "nested deeper"},
      {"unknown dtype", raw("{\"t\":{\"dtype\":\"F64\",\"shape\":[2],\"data_offsets\":[0,16]}}"),
       "tensor 't': unknown dtype 'F64'"},
      {"negative dimension",
       raw("{\"t\":{\"dtype\":\"F32\",\"shape\":[-4],\"data_offsets\":[0,16]}}"),
       "tensor 't': shape [-4] has a dimension"},
      {"shape overflow",
       raw("{\"t\":{\"dtype\":\"F32\",\"shape\":[4294967296,4294967296,4294967296],"
           "\"data_offsets\":[0,16]}}"),
       "tensor 't': shape"},
      {"offsets past the data",
       raw("{\"t\":{\"dtype\":\"U8\",\"shape\":[1990],\"data_offsets\":[10,2000]}}"),
       "m.safetensors: tensor 't': data_offsets [10, 2000] past the end of the data section (16 "
       "bytes)"},
      {"overlap",
       raw("{\"a\":{\"dtype\":\"F32\",\"shape\":[2],\"data_offsets\":[0,8]},"
           "\"b\":{\"dtype\":\"F32\",\"shape\":[2],\"data_offsets\":[4,12]}}"),
       "tensor 'b': data_offsets [4, 12] overlap tensor 'a' [0, 8]"},
      {"size mismatch", raw("{\"t\":{\"dtype\":\"F32\",\"shape\":[3],\"data_offsets\":[0,16]}}"),
       "tensor 't': data_offsets [0, 16] hold 16 bytes but shape [3] of F32 needs 12"},
      {"reversed offsets", raw("{\"t\":{\"dtype\":\"U8\",\"shape\":[0],\"data_offsets\":[8,4]}}"),
       "end before they begin"},
      {"float offsets", raw("{\"t\":{\"dtype\":\"U8\",\"shape\":[4],\"data_offsets\":[0.0,4]}}"),
       "'data_offsets' must be two non-negative integers"},
      {"unknown entry field",
       raw("{\"t\":{\"dtype\":\"U8\",\"shape\":[4],\"data_offsets\":[0,4],\"x\":1}}"),
       "tensor 't': unknown field 'x'"},
      {"duplicate tensor",
       raw("{\"t\":{\"dtype\":\"U8\",\"shape\":[4],\"data_offsets\":[0,4]},"
           "\"t\":{\"dtype\":\"U8\",\"shape\":[4],\"data_offsets\":[4,8]}}"),
       "tensor 't' appears twice"},
      {"metadata not strings", raw("{\"__metadata__\":{\"format\":1}}"),
       "__metadata__ 'format' is not a string"},
      {"no metadata", raw("{}"), "not a timotion model file"},
      {"wrong format", edit_header(good, [](json& h) { h["__metadata__"]["format"] = "gguf"; }),
       "format is 'gguf'"},
      {"future version",
       edit_header(good, [](json& h) { h["__metadata__"]["format_version"] = "2"; }),
       "format_version '2' is not supported"},
      {"wrong shape",
       edit_header(good,
                   [](json& h) {
                     h[kW]["shape"] = {64, 256};
                   }),
       "tensor '" + kW + "' has shape [64, 256], expected [128, 128]"},
      {"missing tensor", edit_header(good, [](json& h) { h.erase(kW); }),
       "tensor '" + kW + "' is missing"},
      {"extra tensor",
       edit_header(good,
                   [](json& h) {
                     h["decoder.net.blocks.7.bonus"] = {
                         {"dtype", "F32"}, {"shape", {0}}, {"data_offsets", {0, 0}}};
                   }),
       "unexpected tensor 'decoder.net.blocks.7.bonus'"},
      {"integer weight",
       edit_header(good,
                   [](json& h) {
                     h[kW]["dtype"] = "I32";  // same size as F32
                   }),
       "tensor '" + kW + "' has dtype I32; weights must be F32, BF16 or F16"},
      {"wrong config field", edit_config(good, [](json& c) { c["ff_size"] = 0; }),
       "config field 'ff_size' must be in"},
      {"config field of the wrong size", edit_config(good, [](json& c) { c["ff_size"] = 64; }),
       "has shape [128, 128], expected [64, 128]"},
      {"missing config field", edit_config(good, [](json& c) { c.erase("num_heads"); }),
       "config field 'num_heads' is missing"},
      {"config not JSON",
       edit_header(good, [](json& h) { h["__metadata__"]["config"] = "{\"arch\": timotion}"; }),
       "config in __metadata__ is not a JSON object"},
      {"vocabulary size against the embedding",
       edit_config(good, [](json& c) { c["clip_vocab"] = 49408; }),
       "tensor 'token_embedding.weight' has shape [514, 64], expected [49408, 64]"},
      {"normalizer of the wrong shape",
       edit_header(good,
                   [](json& h) {
                     h["normalizer.std"]["shape"] = {131, 2};
                   }),
       "tensor 'normalizer.std' must be F32 [262]"},
      {"no normalizer", edit_header(good, [](json& h) { h.erase("normalizer.mean"); }),
       "tensor 'normalizer.mean' is missing"},
      // issue 19: repeated keys JSON parsers disagree on, unbounded arrays, bad values
      {"duplicate field in an entry",
       raw("{\"t\":{\"dtype\":\"U8\",\"shape\":[4],\"shape\":[2],\"data_offsets\":[0,4]}}"),
       "tensor 't': field 'shape' appears twice"},
      {"duplicate metadata key", raw("{\"__metadata__\":{\"format\":\"a\",\"format\":\"b\"}}"),
       "__metadata__ key 'format' appears twice"},
      {"duplicate metadata", raw("{\"__metadata__\":{},\"__metadata__\":{}}"),
       "'__metadata__' appears twice"},
      {"rank 9",
       raw("{\"t\":{\"dtype\":\"U8\",\"shape\":[1,1,1,1,1,1,1,1,1],\"data_offsets\":[0,1]}}"),
       "tensor 't': an array holds more than 8 values"},
      {"long data_offsets",
       raw("{\"t\":{\"dtype\":\"U8\",\"shape\":[1],\"data_offsets\":[0,1,1]}}"),
       "'data_offsets' must be two non-negative integers"},
      {"NaN weight", poke(good, kW, 5, std::nanf("")),
       "tensor '" + kW + "' has nan at index 5 (weights must be finite)"},
      {"infinite weight", poke(good, kW, 17, -INFINITY),
       "tensor '" + kW + "' has -inf at index 17 (weights must be finite)"},
      {"huge weight", poke(good, "decoder.net.out.linear.bias", 0, 3e38f),
       "tensor 'decoder.net.out.linear.bias' has 3e+38 at index 0 (weights must be of magnitude "
       "1e20 at most)"},
      {"zero std", poke(good, "normalizer.std", 9, 0.f),
       "tensor 'normalizer.std' has 0 at index 9 (a standard deviation must be positive)"},
      {"negative std", poke(good, "normalizer.std", 0, -1.f),
       "tensor 'normalizer.std' has -1 at index 0 (a standard deviation must be positive)"},
      {"merges of unknown symbols", with_merges(good, "t h\nzz q"),
       "tensor 'tokenizer.merges': BPE merges line 2: 'zz' is not a vocabulary symbol"},
      {"max_len below the diffusion steps", edit_config(good, [](json& c) { c["max_len"] = 999; }),
       "config field 'max_len' must be 1000 (train_steps"},
      {"train_steps other than the schedule's",
       edit_config(good, [](json& c) { c["train_steps"] = 500; }),
       "config field 'train_steps' must be 1000 (the training steps of the cosine schedule"},
      {"default_cfg past the bound", edit_config(good, [](json& c) { c["default_cfg"] = 1e308; }),
       "config field 'default_cfg' must be 0 to 100 (got 1e+308)"},
      {"negative default_cfg", edit_config(good, [](json& c) { c["default_cfg"] = -1; }),
       "config field 'default_cfg' must be 0 to 100 (got -1)"},
  };
  for (const Case& c : cases) {
    std::string e = load_error(c.bytes);
    EXPECT_NE(e.find(c.needle), std::string::npos) << c.what << ": got \"" << e << "\"";
    EXPECT_EQ(e.find('\n'), std::string::npos) << c.what << ": " << e;
    EXPECT_EQ(e.rfind("m.safetensors: ", 0), 0u) << c.what << ": " << e;
  }
  // Truncated anywhere: an error, never a crash.
  for (size_t cut : {size_t(0), size_t(3), size_t(8), size_t(9), size_t(hn / 2), size_t(hn + 7),
                     size_t(hn + 8), size_t(hn + 9), good.size() / 2, good.size() - 1}) {
    std::vector<uint8_t> t(good.begin(), good.begin() + cut);
    std::string e = load_error(t);
    EXPECT_EQ(e.rfind("m.safetensors: ", 0), 0u) << "cut at " << cut << ": " << e;
  }
  for (size_t cut = 8; cut < hn + 8; cut += 97) {
    std::string e = load_error(std::vector<uint8_t>(good.begin(), good.begin() + cut));
    EXPECT_NE(e.find("past the end of the file"), std::string::npos) << cut << ": " << e;
  }
  std::string e = load_error(std::vector<uint8_t>(good.begin(), good.end() - 1));
  EXPECT_NE(e.find("past the end of the data section"), std::string::npos) << e;
}

TEST(ModelFile, RandomHeaderDamageNeverCrashes) {
  const std::vector<uint8_t> good = small_model("tiny-mamba-causal");
  uint64_t hn = 0;
  for (int i = 7; i >= 0; --i) hn = (hn << 8) | good[i];
  uint64_t s = 12345;
  int errors = 0;
  for (int it = 0; it < 400; ++it) {
    std::vector<uint8_t> b = good;
    for (int k = 0; k < 1 + it % 4; ++k) {
      s = s * 6364136223846793005ull + 1442695040888963407ull;
      size_t pos = (s >> 33) % (hn + 8);
      b[pos] = uint8_t(s >> 17);
    }
    std::string e = load_error(std::move(b));
    if (e != "OK") {
      ++errors;
      EXPECT_EQ(e.rfind("m.safetensors: ", 0), 0u) << e;
    }
  }
  EXPECT_GT(errors, 250);
  // The low-level parser, on arbitrary bytes.
  for (int it = 0; it < 2000; ++it) {
    std::vector<uint8_t> b(it % 64);
    for (auto& x : b) x = uint8_t((s = s * 6364136223846793005ull + 1) >> 56);
    if (b.size() >= 8) std::memset(b.data() + 1, 0, 7), b[0] = uint8_t(b.size() - 8);
    try {
      st::parse(b.data(), b.size(), "fuzz");
    } catch (const Error&) {
    }
  }
}

TEST(Safetensors, WriterAlignsAndRoundTrips) {
  std::vector<st::TensorDecl> d = {{"a", st::DType::U8, {3}},   {"b", st::DType::F32, {2, 2}},
                                   {"c", st::DType::BF16, {5}}, {"d", st::DType::I64, {1}},
                                   {"e", st::DType::F16, {0}},  {"f", st::DType::I32, {2}}};
  st::Image img = st::layout(d, {{"k", "v"}});
  // Packed without gaps by dtype size: each tensor aligned to its own dtype size.
  for (size_t i = 0; i < d.size(); ++i) EXPECT_EQ(img.offsets[i] % st::dtype_size(d[i].dtype), 0u);
  img.bytes[img.offsets[1]] = 2;
  std::string path = test::temp_dir() + "/w.safetensors";
  write_file_atomic(path, img.bytes.data(), img.bytes.size());
  auto f = st::File::open(path);
  EXPECT_EQ(f->header().data_offset % 8, 0u);
  EXPECT_EQ(f->header().metadata.at("k"), "v");
  ASSERT_EQ(f->header().tensors.size(), d.size());
  const st::TensorInfo* b = f->header().find("b");
  ASSERT_NE(b, nullptr);
  EXPECT_EQ(b->shape, (std::vector<int64_t>{2, 2}));
  EXPECT_EQ(b->end - b->begin, 16u);
  EXPECT_EQ(f->bytes(*b)[0], 2);
  EXPECT_EQ(f->header().find("c")->dtype, st::DType::BF16);
  EXPECT_EQ(f->header().find("z"), nullptr);
  EXPECT_THROW(st::File::open(path + ".absent"), Error);
}

// --- the converter's errors -------------------------------------------------------------

struct Convert {
  std::string dir = test::temp_dir();
  std::string out = dir + "/out.safetensors";
  test::RunResult run(const std::string& ckpt, const std::string& extra = "") {
    std::string s = test::shared_dir();
    return test::run("/usr/bin/python3 " +
                     test::shell_quote(test::source_dir() + "/tools/convert_checkpoint.py") +
                     " --ckpt " + test::shell_quote(ckpt) + " --vocab " +
                     test::shell_quote(s + "/data/clip/bpe_simple_vocab_16e6.txt.gz") + " --mean " +
                     test::shell_quote(s + "/data/interhuman/global_mean.npy") + " --std " +
                     test::shell_quote(s + "/data/interhuman/global_std.npy") + " --out " +
                     test::shell_quote(out) + " " + extra);
  }
  // Exit 1, exactly one error line (besides the pickle warning), no output file left.
  void expect_error(const test::RunResult& r, const std::string& needle) {
    EXPECT_EQ(r.code, 1) << r.err;
    int lines = 0;
    std::istringstream ls(r.err);
    std::string l, err;
    while (std::getline(ls, l))
      if (l.rfind("warning: ", 0) != 0 && l.rfind("note: ", 0) != 0) ++lines, err = l;
    EXPECT_EQ(lines, 1) << r.err;
    EXPECT_EQ(err.rfind("convert_checkpoint: error: ", 0), 0u) << r.err;
    EXPECT_NE(err.find(needle), std::string::npos) << r.err;
    EXPECT_FALSE(std::ifstream(out).good()) << out << " was left behind";
    for (const auto& e : std::filesystem::directory_iterator(dir))
      EXPECT_EQ(e.path().filename().string().find("out.safetensors"), std::string::npos)
          << e.path();
  }
};

TEST(Converter, RejectsBadInputsWithOneLine) {
  TMO_REQUIRE_TORCH();
  TMO_REQUIRE_GOLDEN(dir, "timotion-lpa");
  Convert c;
  // A random file.
  std::string junk = c.dir + "/junk.ckpt";
  {
    std::ofstream f(junk, std::ios::binary);
    for (int i = 0; i < 4096; ++i) f.put(char(i * 7919 % 251));
  }
  c.expect_error(c.run(junk), "not a PyTorch checkpoint");
  c.expect_error(c.run(c.dir + "/absent.ckpt"), "no such file");
  // Checkpoints made with torch: no state_dict, an unknown architecture, a key removed, a
  // wrong shape.
  std::string py =
      "import torch,gzip,io,sys\nd=sys.argv[2]\n"
      "ck=torch.load(io.BytesIO(gzip.open(sys.argv[1]).read()),map_location='cpu')\n"
      "sd=ck['state_dict']\n"
      "torch.save({'weights':{}},d+'/nosd.ckpt')\n"
      "torch.save({'state_dict':{'model.foo.weight':torch.zeros(2)}},d+'/arch.ckpt')\n"
      "a=dict(sd);del a['model.decoder.net.blocks.1.ffn.linear2.bias']\n"
      "torch.save({'state_dict':a},d+'/missing.ckpt')\n"
      "b=dict(sd);b['model.decoder.net.blocks.0.linear.weight']=torch.zeros(64,127)\n"
      "torch.save({'state_dict':b},d+'/shape.ckpt')\n"
      "e=dict(sd);e['model.decoder.net.extra']=torch.zeros(3)\n"
      "torch.save({'state_dict':e},d+'/extra.ckpt')\n";
  { std::ofstream(c.dir + "/make.py") << py; }
  test::RunResult r =
      test::run("/usr/bin/python3 " + test::shell_quote(c.dir + "/make.py") + " " +
                test::shell_quote(dir + "/timotion.ckpt.gz") + " " + test::shell_quote(c.dir));
  ASSERT_EQ(r.code, 0) << r.err;
  c.expect_error(c.run(c.dir + "/nosd.ckpt"), "no 'state_dict'");
  c.expect_error(c.run(c.dir + "/arch.ckpt"), "unrecognised architecture");
  c.expect_error(c.run(c.dir + "/missing.ckpt", "--heads 4"),
                 "missing key 'model.decoder.net.blocks.1.ffn.linear2.bias'");
  c.expect_error(c.run(c.dir + "/shape.ckpt", "--heads 4"),
                 "key 'model.decoder.net.blocks.0.linear.weight' has shape [64, 127], expected "
                 "[64, 128]");
  c.expect_error(c.run(c.dir + "/extra.ckpt", "--heads 4"),
                 "unexpected key 'model.decoder.net.extra'");
  std::string plain = c.dir + "/shape.ckpt";
  c.expect_error(c.run(plain, "--heads 5 --vocab " + test::shell_quote(junk)),
                 "not a gzip-compressed BPE vocabulary");
  {
    float ten[10] = {};
    write_npy(c.dir + "/ten.npy", ten, {10});
  }
  c.expect_error(c.run(plain, "--std " + test::shell_quote(c.dir + "/ten.npy")),
                 "the std must be 262 floats");
  c.expect_error(c.run(plain, "--mean " + test::shell_quote(junk)), "not a .npy file");
}

TEST(Converter, HeadsDefaultToTheRelease) {
  TMO_REQUIRE_TORCH();
  TMO_REQUIRE_GOLDEN(dir, "intergen");
  Convert c;
  std::string ck = c.dir + "/ig.ckpt";
  ASSERT_EQ(test::run("gzip -dc " + test::shell_quote(dir + "/intergen.ckpt.gz") + " > " +
                      test::shell_quote(ck))
                .code,
            0);
  test::RunResult r = c.run(ck, "--dtype bf16");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("is a pickle"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("--heads not given: using 8"), std::string::npos) << r.err;
  auto m = ModelFile::open(c.out);
  EXPECT_EQ(m->config().num_heads, 8);
  EXPECT_EQ(m->config().arch, Arch::intergen);
  EXPECT_EQ(m->storage_dtype(), "bf16");
  // --heads that does not divide the width is refused.
  std::remove(c.out.c_str());
  c.expect_error(c.run(ck, "--heads 7"), "--heads 7 does not divide the attention width 64");
}

// Issue 19, item 1 (converter half): its temporary was "<out>.tmp.<pid>" opened with open(.,
// "wb"), so a pre-placed link made it write into the linked file. Now mkstemp in the
// destination folder (O_EXCL, no link followed); a destination that is not a regular file, or
// that is an input, is refused before any work. Needs only Python and NumPy (no torch).
TEST(Converter, TemporaryFollowsNoLinkAndBadOutputsAreRefused) {
  if (test::run("/usr/bin/python3 -c 'import numpy'").code != 0)
    GTEST_SKIP() << "/usr/bin/python3 with numpy is absent: skipping";
  std::string d = test::temp_dir(), other = test::temp_dir();
  { std::ofstream(other + "/precious") << "precious"; }
  const std::string py = d + "/w.py";
  {
    std::ofstream(py) << "import sys\nsys.path.insert(0, " << json(test::source_dir() + "/tools")
                      << ")\nimport convert_checkpoint as cc\n"
                         "try:\n"
                         "    if sys.argv[1] == 'write':\n"
                         "        cc.write_safetensors(sys.argv[2], [('a', 'U8', [3], b'abc')], "
                         "{'format': 'x'})\n"
                         "    else:\n"
                         "        cc.check_output(sys.argv[2], [('--vocab', sys.argv[3])])\n"
                         "except cc.ConvertError as e:\n"
                         "    print(e, file=sys.stderr)\n"
                         "    sys.exit(1)\n";
  }
  const std::string out = d + "/out.safetensors";
  test::RunResult r = test::run(
      "bash -c " + test::shell_quote("ln -s " + test::shell_quote(other + "/precious") + " " +
                                     test::shell_quote(out) + ".tmp.$$ && exec /usr/bin/python3 " +
                                     test::shell_quote(py) + " write " + test::shell_quote(out)));
  ASSERT_EQ(r.code, 0) << r.err;
  {
    std::ifstream f(other + "/precious");
    std::string s((std::istreambuf_iterator<char>(f)), {});
    EXPECT_EQ(s, "precious");
  }
  auto f = st::File::open(out);
  ASSERT_NE(f->header().find("a"), nullptr);
  for (const auto& e : std::filesystem::directory_iterator(d))
    EXPECT_EQ(e.path().filename().string().rfind(".timotion-", 0), std::string::npos) << e.path();
  auto check = [&](const std::string& o, const std::string& in) {
    return test::run("/usr/bin/python3 " + test::shell_quote(py) + " check " +
                     test::shell_quote(o) + " " + test::shell_quote(in));
  };
  ASSERT_EQ(::mkfifo((d + "/fifo").c_str(), 0600), 0);
  r = check(d + "/fifo", d + "/v.gz");
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("is not a regular file: refusing to replace it"), std::string::npos)
      << r.err;
  r = check(d + "/./out.safetensors", out);
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("would overwrite the input --vocab"), std::string::npos) << r.err;
  EXPECT_EQ(check(d + "/new.safetensors", out).code, 0);
}

}  // namespace
}  // namespace tmo
