// `timotion embed` and `timotion evaluate` on a tiny synthetic evaluator: the metrics from motion
// equal the metrics from the embeddings `embed` wrote (same seed, same draws); replications give
// a mean and an interval; every bad input is one line on stderr, exit 2 for usage and 1
// otherwise, and leaves no output file.
#include <gtest/gtest.h>

#include <nlohmann/json.hpp>

#include <filesystem>
#include <fstream>

#include "graph/npy.h"
#include "support/cli_failure.h"
#include "support/support.h"

namespace fs = std::filesystem;
using tmo::test::run;
using tmo::test::shell_quote;

namespace {

constexpr int64_t N = 40, T = 12, MR = 18;  // 40 samples of 12 frames; 3 prompts x 6 for MModality

using tmo::test::randn;

struct Inputs {
  std::string dir, model, gen_model;
};

const Inputs& inputs() {
  static Inputs in = [] {
    Inputs r;
    r.dir = tmo::test::temp_dir();
    const std::string& d = r.dir;
    r.model = d + "/e.safetensors";
    r.gen_model = d + "/g.safetensors";
    std::string exe = shell_quote(tmo::test::timotion_exe());
    EXPECT_EQ(run(exe + " make-model --preset tiny-evaluator --seed 2 --out " + r.model).code, 0);
    EXPECT_EQ(run(exe + " make-model --preset tiny-transformer --seed 2 --out " + r.gen_model).code,
              0);
    tmo::write_npy(d + "/gen.npy", randn(N * T * 524, 1).data(), {N, T, 524});
    tmo::write_npy(d + "/gt.npy", randn(N * T * 524, 2).data(), {N, T, 2, 262});
    tmo::write_npy(d + "/gt39.npy", randn(39 * T * 524, 3).data(), {39, T, 524});
    tmo::write_npy(d + "/mm.npy", randn(MR * T * 524, 4).data(), {MR, T, 524});
    tmo::write_npy(d + "/gen_w.npy", randn(N * T * 500, 5).data(), {N, T, 500});
    std::vector<float> nan = randn(N * T * 524, 6);
    nan[777] = std::numeric_limits<float>::quiet_NaN();
    tmo::write_npy(d + "/gen_nan.npy", nan.data(), {N, T, 524});
    std::vector<int32_t> lens(N), bad(N);
    for (int64_t i = 0; i < N; ++i)
      lens[size_t(i)] = int32_t(1 + i % T), bad[size_t(i)] = int32_t(T);
    bad[5] = T + 1;
    tmo::write_npy_i32(d + "/lens.npy", lens.data(), {N});
    tmo::write_npy_i32(d + "/lens_bad.npy", bad.data(), {N});
    std::ofstream t(d + "/texts.txt"), t39(d + "/texts39.txt");
    for (int64_t i = 0; i < N; ++i) {
      t << "two people number " << i << " dance\n";
      if (i < 39) t39 << "prompt " << i << "\n";
    }
    return r;
  }();
  return in;
}

std::string exe() { return shell_quote(tmo::test::timotion_exe()); }

// The metrics of a motion set with the given draws settings, from motion.
const std::string kSmall = " --r-batch 8 --diversity-times 10 --mm-times 3";

nlohmann::json parse_file(const std::string& p) {
  std::vector<uint8_t> b = tmo::read_file(p);
  return nlohmann::json::parse(b.begin(), b.end());
}

TEST(EvaluateCli, FromMotionEqualsFromEmbeddings) {
  const Inputs& in = inputs();
  const std::string& d = in.dir;
  std::string c = tmo::test::temp_dir();
  auto r = run(exe() + " evaluate --model " + in.model + " --gen " + d + "/gen.npy --gen-lens " +
               d + "/lens.npy --texts " + d + "/texts.txt --gt " + d + "/gt.npy --mm " + d +
               "/mm.npy --mm-repeats 6 --seed 4" + kSmall + " --out " + c + "/a.json");
  ASSERT_EQ(r.code, 0) << r.err;
  // the same through embed
  for (auto [src, lens, out] :
       {std::tuple<std::string, std::string, std::string>{"gen", "lens", "ge"},
        {"gt", "", "te_gt"},
        {"mm", "", "me"}}) {
    std::string l = lens.empty() ? "" : " --lens " + d + "/" + lens + ".npy";
    auto e = run(exe() + " embed --model " + in.model + " --motion " + d + "/" + src + ".npy" + l +
                 " --motion-out " + c + "/" + out + ".npy");
    ASSERT_EQ(e.code, 0) << e.err;
  }
  auto e = run(exe() + " embed --model " + in.model + " --texts " + d + "/texts.txt --text-out " +
               c + "/tx.npy");
  ASSERT_EQ(e.code, 0) << e.err;
  tmo::NpyArray me = tmo::read_npy(c + "/me.npy");
  ASSERT_EQ(me.shape, (std::vector<int64_t>{MR, 512}));
  tmo::write_npy(c + "/me3.npy", me.f32.data(), {3, 6, 512});
  r = run(exe() + " evaluate --gen-emb " + c + "/ge.npy --text-emb " + c + "/tx.npy --gt-emb " + c +
          "/te_gt.npy --mm-emb " + c + "/me3.npy --seed 4" + kSmall + " --out " + c + "/b.json");
  ASSERT_EQ(r.code, 0) << r.err;
  nlohmann::json a = parse_file(c + "/a.json"), b = parse_file(c + "/b.json");
  EXPECT_EQ(a, b);
  for (const char* k : {"MM_dist", "FID", "diversity", "multimodality"})
    EXPECT_TRUE(a[k].is_number()) << k;
  EXPECT_EQ(a["R_precision"].size(), 3u);
  EXPECT_EQ(a["samples"], 40);
  EXPECT_EQ(a["ci95"]["FID"], 0.0);
}

TEST(EvaluateCli, ReplicationsGiveMeanAndInterval) {
  const Inputs& in = inputs();
  const std::string& d = in.dir;
  auto r = run(exe() + " evaluate --model " + in.model + " --gen " + d + "/gen.npy --texts " + d +
               "/texts.txt --gt " + d + "/gt.npy --mm " + d +
               "/mm.npy --mm-repeats 6 --replications 2 --shuffle" + kSmall);
  ASSERT_EQ(r.code, 0) << r.err;
  nlohmann::json j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j["replications"], 2);
  EXPECT_GT(j["ci95"]["diversity"].get<double>(), 0);  // new draws per replication
  EXPECT_GT(j["ci95"]["multimodality"].get<double>(), 0);
  EXPECT_GE(j["ci95"]["FID"].get<double>(), 0);
  for (int k = 0; k < 3; ++k) {
    EXPECT_GE(j["R_precision"][k].get<double>(), 0);
    EXPECT_LE(j["R_precision"][k].get<double>(), 1);
  }
}

// A `batch` output folder (manifest + D/<id>/<k>.npy) gives what the same motion stacked in
// arrays gives: sample 0 of each prompt is the generated set, the prompts with 6 samples the
// multimodality set.
TEST(EvaluateCli, BatchFolderEqualsArrays) {
  const Inputs& in = inputs();
  const std::string& d = in.dir;
  std::string c = tmo::test::temp_dir(), D = c + "/out";
  tmo::NpyArray gen = tmo::read_npy(d + "/gen.npy"), mm = tmo::read_npy(d + "/mm.npy");
  std::ofstream prompts(c + "/prompts.jsonl");
  fs::create_directories(D);
  std::ofstream manifest(D + "/manifest.jsonl");
  std::vector<float> mm_eq;
  const size_t S = size_t(T * 524);
  for (int64_t i = 0; i < N; ++i) {
    const std::string id = "g" + std::to_string(i);
    prompts << "{\"id\": \"" << id << "\", \"text\": \"two people number " << i
            << " dance\", \"samples\": " << (i < 3 ? 6 : 1) << "}\n";
    fs::create_directories(D + "/" + id);
    for (int64_t k = 0; k < (i < 3 ? 6 : 1); ++k) {
      const float* src =
          k == 0 ? gen.f32.data() + size_t(i) * S : mm.f32.data() + size_t(i * 6 + k) * S;
      tmo::write_npy(D + "/" + id + "/" + std::to_string(k) + ".npy", src, {T, 2, 262});
      if (i < 3) mm_eq.insert(mm_eq.end(), src, src + S);
      manifest << "{\"id\": \"" << id << "\", \"k\": " << k << ", \"files\": [\"" << id << "/" << k
               << ".npy\"]}\n";
    }
  }
  prompts.close();
  manifest.close();
  tmo::write_npy(c + "/mm_eq.npy", mm_eq.data(), {MR, T, 524});
  auto a = run(exe() + " evaluate --model " + in.model + " --gen-dir " + D + " --prompts " + c +
               "/prompts.jsonl --gt " + d + "/gt.npy --seed 3" + kSmall);
  ASSERT_EQ(a.code, 0) << a.err;
  auto b = run(exe() + " evaluate --model " + in.model + " --gen " + d + "/gen.npy --texts " + d +
               "/texts.txt --mm " + c + "/mm_eq.npy --mm-repeats 6 --gt " + d + "/gt.npy --seed 3" +
               kSmall);
  ASSERT_EQ(b.code, 0) << b.err;
  EXPECT_EQ(nlohmann::json::parse(a.out), nlohmann::json::parse(b.out));
}

struct Case {
  const char* name;
  std::string args;  // {M} evaluator, {G} a denoiser model, {D} inputs, {C} this case's folder
  int code;
  const char* message;
};

std::vector<Case> cases() {
  const std::string ev0 =
                        "evaluate --model {M} --texts {D}/texts.txt --gt {D}/gt.npy --r-batch 8"
                        " --out {C}/out.json ",
                    ev = ev0 + "--diversity-times 10 --mm-times 3 ";
  const std::string em = "embed --model {M} --motion-out {C}/out.npy ";
  return {
      // exit 1: the data
      {"counts_gen_texts",
       "evaluate --model {M} --gen {D}/gen.npy --texts {D}/texts39.txt" + kSmall +
           " --out {C}/out.json",
       1, "counts disagree: the prompts .* has 39 rows, --gen has 40"},
      {"counts_gen_gt",
       "evaluate --model {M} --gen {D}/gen.npy --gt {D}/gt39.npy" + kSmall + " --out {C}/out.json",
       1, "counts disagree: --gt has 39 rows, --gen has 40"},
      {"length_above_T", ev + "--gen {D}/gen.npy --gen-lens {D}/lens_bad.npy", 1,
       "--gen-lens .*: length 13 of motion 5 is outside 1\\.\\.12"},
      {"non_finite", ev + "--gen {D}/gen_nan.npy", 1,
       "--gen .*gen_nan\\.npy: value 777 is not finite"},
      {"feature_size", ev + "--gen {D}/gen_w.npy", 1,
       "--gen .*: shape \\(40, 12, 500\\), expected \\(B, T, 524\\) or \\(B, T, 2, 262\\)"},
      {"few_for_diversity", ev0 + "--gen {D}/gen.npy --diversity-times 40", 1,
       "diversity: 40 generated samples, not more than the 40 diversity pairs"},
      {"few_repeats",
       ev0 + "--gen {D}/gen.npy --mm {D}/mm.npy --mm-repeats 6 --mm-times 6 --diversity-times 10",
       1, "multimodality: 6 samples per prompt, not more than the 6 pairs"},
      {"mm_not_multiple", ev + "--gen {D}/gen.npy --mm {D}/mm.npy --mm-repeats 7", 1,
       "--mm has 18 motions, not a multiple of --mm-repeats 7"},
      {"not_an_evaluator",
       "evaluate --model {G} --gen {D}/gen.npy --texts {D}/texts.txt" + kSmall +
           " --out {C}/out.json",
       1, "is a timotion model, not an evaluator"},
      {"embed_non_finite", em + "--motion {D}/gen_nan.npy", 1, "value 777 is not finite"},
      {"embed_lens_count", em + "--motion {D}/gt39.npy --lens {D}/lens.npy", 1,
       "--lens .* has 40 lengths but --motion has 39 motions"},
      {"generate_with_evaluator", "generate --model {M} --text hi --steps 10 --out {C}/out.npy", 1,
       "is an evaluator model \\(InterCLIP\\)"},
      {"prompts_not_jsonl",
       "evaluate --model {M} --gen-dir {D} --prompts {D}/texts.txt" + kSmall +
           " --out {C}/out.json",
       1, "--prompts .*texts\\.txt: line 1 is not a JSON object"},
      // exit 2: usage
      {"folder_without_prompts", "evaluate --model {M} --gen-dir {D} --out {C}/out.json", 2,
       "--gen-dir needs --prompts"},
      {"no_inputs", "evaluate --model {M} --out {C}/out.json", 2, "give generated motion"},
      {"gen_and_gen_emb", ev + "--gen {D}/gen.npy --gen-emb {D}/gen.npy", 2,
       "give --gen or --gen-emb, not both"},
      {"pairs_with_replications",
       ev + "--gen {D}/gen.npy --div-pairs {D}/lens.npy {D}/lens.npy --replications 2", 2,
       "--div-pairs / --mm-pairs fix the draws"},
      {"mm_without_repeats", ev + "--gen {D}/gen.npy --mm {D}/mm.npy", 2,
       "--mm needs --mm-repeats"},
      {"sets_vs_replications", ev + "--gen {D}/gen.npy --gen {D}/gen.npy --replications 3", 2,
       "given 2 times: give it once, or --replications times"},
      {"embed_nothing", "embed --model {M}", 2, "give --motion and/or --text"},
      {"embed_motion_without_out", "embed --model {M} --motion {D}/gen.npy", 2,
       "--motion and --motion-out go together"},
      {"embed_no_model", "embed --motion {D}/gen.npy --motion-out {C}/out.npy", 2, "--model"},
  };
}

class EvaluateErrors : public ::testing::TestWithParam<Case> {};

TEST_P(EvaluateErrors, OneLineNoFile) {
  const Case& k = GetParam();
  const Inputs& in = inputs();
  std::string c = tmo::test::temp_dir();
  auto r =
      run(exe() + " " +
          tmo::test::expand(
              k.args, {{"{M}", in.model}, {"{G}", in.gen_model}, {"{D}", in.dir}, {"{C}", c}}));
  EXPECT_TRUE(tmo::test::fails_with_one_line(r, k.code, k.message));
  EXPECT_TRUE(fs::is_empty(c)) << "a file was left in " << c;
}

INSTANTIATE_TEST_SUITE_P(Cases, EvaluateErrors, ::testing::ValuesIn(cases()),
                         [](const auto& info) { return std::string(info.param.name); });

}  // namespace
