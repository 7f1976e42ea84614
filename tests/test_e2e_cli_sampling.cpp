// `timotion inbetween` and `generate` end to end on a tiny synthetic model with a non-trivial
// normalization: the kept frames round-trip normalize/denormalize, the seed and the thread
// count decide the output exactly as documented.
#include <nlohmann/json.hpp>
#include <random>

#include "graph/npy.h"
#include "kernels/kernels.h"
#include "support/support.h"

namespace {

using tmo::test::run;
using tmo::test::shell_quote;

constexpr int64_t P = 262;

struct Env {
  std::string dir, model;
  std::vector<float> mean, std;
};

const Env& env() {
  static Env e = [] {
    Env r;
    r.dir = tmo::test::temp_dir();
    r.model = r.dir + "/m.safetensors";
    std::mt19937 g(21);
    std::uniform_real_distribution<float> um(-2, 2), us(0.3f, 3.0f);
    for (int i = 0; i < P; ++i) r.mean.push_back(um(g)), r.std.push_back(us(g));
    tmo::write_npy(r.dir + "/mean.npy", r.mean.data(), {P});
    tmo::write_npy(r.dir + "/std.npy", r.std.data(), {P});
    auto res = run(shell_quote(tmo::test::timotion_exe()) +
                   " make-model --preset tiny-transformer --seed 2 --mean " +
                   shell_quote(r.dir + "/mean.npy") + " --std " + shell_quote(r.dir + "/std.npy") +
                   " --out " + shell_quote(r.model));
    EXPECT_EQ(res.code, 0) << res.err;
    return r;
  }();
  return e;
}

tmo::test::RunResult timotion(const std::string& args) {
  return run(shell_quote(tmo::test::timotion_exe()) + " " + args);
}

TEST(CliInbetween, KeepsTheEndsOfTheGroundTruth) {
  const Env& e = env();
  ASSERT_FALSE(HasFailure());
  const int64_t T = 40, fix = 4;  // --ratio 0.1: frames [0, 4) and [36, 40)
  // A denormalized ground truth: normal draws scaled by std and shifted by mean.
  std::mt19937 g(5);
  std::normal_distribution<float> n;
  std::vector<float> gt(size_t(T * 2 * P));
  for (size_t i = 0; i < gt.size(); ++i) gt[i] = n(g) * e.std[i % P] + e.mean[i % P];
  std::string d = tmo::test::temp_dir();
  tmo::write_npy(d + "/gt.npy", gt.data(), {T, 2, P});
  auto r = timotion("inbetween --model " + shell_quote(e.model) +
                    " --text 'one waves, the other waves back' --steps 10 --ratio 0.1 --motion " +
                    shell_quote(d + "/gt.npy") + " --out " + shell_quote(d + "/out.npy"));
  ASSERT_EQ(r.code, 0) << r.err;
  tmo::NpyArray out = tmo::read_npy(d + "/out.npy");
  ASSERT_EQ(out.shape, (std::vector<int64_t>{1, T, 2, P}));
  const size_t per = size_t(2 * P);
  for (int64_t t = 0; t < T; ++t) {
    const float *o = &out.f32[size_t(t) * per], *w = &gt[size_t(t) * per];
    double err = tmo::test::rel_err(o, w, per);
    if (t < fix || t >= T - fix)
      EXPECT_LT(err, 1e-6) << "kept frame " << t;
    else
      EXPECT_GT(err, 1e-3) << "generated frame " << t << " equals the ground truth";
  }
}

std::vector<uint8_t> generate(const std::string& extra) {
  const Env& e = env();
  std::string d = tmo::test::temp_dir();
  auto r = timotion("generate --model " + shell_quote(e.model) +
                    " --text 'two people dance' --text 'a hug' --frames 30 --steps 10 " + extra +
                    " --out " + shell_quote(d + "/o.npy"));
  EXPECT_EQ(r.code, 0) << r.err;
  return tmo::read_file(d + "/o.npy");
}

std::vector<float> values(const std::vector<uint8_t>& npy) {
  std::string path = tmo::test::temp_dir() + "/v.npy";
  FILE* f = std::fopen(path.c_str(), "wb");
  std::fwrite(npy.data(), 1, npy.size(), f);
  std::fclose(f);
  return tmo::read_npy(path).f32;
}

TEST(CliDeterminism, SameSeedSameThreadsSameBytes) {
  for (const std::string eta : {"0", "1"}) {
    auto a = generate("--seed 7 --threads 2 --eta " + eta);
    auto b = generate("--seed 7 --threads 2 --eta " + eta);
    ASSERT_FALSE(a.empty());
    EXPECT_TRUE(a == b) << "eta " << eta << ": two runs differ";
  }
}

TEST(CliDeterminism, ThreadCountChangesOnlyRounding) {
  auto one = values(generate("--seed 7 --threads 1"));
  auto two = values(generate("--seed 7 --threads 2"));
  ASSERT_EQ(one.size(), size_t(2 * 30 * 2 * P));
  EXPECT_LT(tmo::test::rel_err(two, one), 1e-5);
  // --threads takes effect: bench (which sets it as generate does) reports the team size the
  // run had, so an ignored --threads 1 would show every core here.
  for (int n : {1, 2}) {
    auto r = timotion("bench --model " + shell_quote(env().model) +
                      " --frames 8 --steps 2 --json --threads " + std::to_string(n));
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_EQ(nlohmann::json::parse(r.out).at("threads").get<int>(), n);
  }
}

TEST(CliDeterminism, DifferentSeedsDifferentMotion) {
  auto a = values(generate("--seed 7 --threads 2"));
  auto b = values(generate("--seed 8 --threads 2"));
  ASSERT_EQ(a.size(), b.size());
  EXPECT_GT(tmo::test::rel_err(b, a), 1e-2);
}

// `bench --json`: the report's figures are there and consistent, the sampling loop made no
// heap allocation, and the matrix-product kernel named is the one the CPU and precision pick.
TEST(CliBench, JsonReportIsComplete) {
  for (const char* precision : {"fp32", "bf16"}) {
    SCOPED_TRACE(precision);
    auto r = timotion("bench --model " + shell_quote(env().model) +
                      " --frames 30 --steps 3 --json --precision " + precision);
    ASSERT_EQ(r.code, 0) << r.err;
    const auto j = nlohmann::json::parse(r.out);
    EXPECT_EQ(j.at("allocations_in_loop").get<int64_t>(), 0);
    EXPECT_TRUE(j.at("allocation_hooks").get<bool>());
    EXPECT_GT(j.at("seconds_per_call").get<double>(), 0);
    EXPECT_GT(j.at("seconds_per_sample").get<double>(), 0);
    EXPECT_GT(j.at("gflop_per_sample").get<double>(), 0);
    EXPECT_GT(j.at("arena_bytes").get<int64_t>(), 0);
    EXPECT_LE(j.at("arena_bytes").get<int64_t>(), j.at("naive_bytes").get<int64_t>());
    // what lies beside the arena: the packed panels, the attention's per-thread scratch, and in
    // bf16 the products' bf16 input copies (none in f32)
    EXPECT_GT(j.at("packed_weight_bytes").get<int64_t>(), 0);
    EXPECT_GT(j.at("thread_scratch_bytes").get<int64_t>(), 0);
    if (std::string(precision) == "fp32")
      EXPECT_EQ(j.at("kernel_buffer_bytes").get<int64_t>(), 0);
    else
      EXPECT_GT(j.at("kernel_buffer_bytes").get<int64_t>(), 0);
    EXPECT_EQ(j.at("frames").get<int>(), 30);
    EXPECT_EQ(j.at("precision").get<std::string>(), precision);
    EXPECT_EQ(j.at("sampler").get<std::string>(), "ddim");
    EXPECT_EQ(j.at("network_calls").get<int>(), 3);
    const std::string kernel = j.at("matmul_kernel").get<std::string>();
    if (std::string(precision) == "fp32") {
      EXPECT_EQ(kernel.find("bf16"), std::string::npos) << kernel;
    } else if (tmo::k::amx_enabled()) {  // the same CPU and TIMOTION_AMX as the child
      EXPECT_EQ(kernel, "tmo:bf16_gemm_32x32_amx");
    } else {
      EXPECT_NE(kernel.find("bf16"), std::string::npos) << kernel;
    }
    if (tmo::k::best_isa() == tmo::k::Isa::avx512) {
      EXPECT_GT(j.at("peak_fma_gflops").get<double>(), 0);
    }
    // the bf16 dot-product peak beside it exactly when the products run on VDPBF16PS
    const bool on_dot = kernel.find("avx512bf16") != std::string::npos;
    EXPECT_EQ(on_dot,
              std::string(precision) == "bf16" && tmo::k::cpu_has_bf16() && !tmo::k::amx_enabled());
    if (on_dot) {
      EXPECT_GT(j.at("peak_bf16_dot_gflops").get<double>(), 0);
      EXPECT_GT(j.at("fraction_of_peak_bf16_dot").get<double>(), 0);
    } else {
      EXPECT_EQ(j.at("peak_bf16_dot_gflops").get<double>(), 0);
    }
  }
}

// `bench --sampler dpmpp-2m`: K + 1 network calls, none of them allocating.
TEST(CliBench, DpmSolverReport) {
  auto r = timotion("bench --model " + shell_quote(env().model) +
                    " --frames 30 --steps 4 --sampler dpmpp-2m --json");
  ASSERT_EQ(r.code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j.at("sampler").get<std::string>(), "dpmpp-2m");
  EXPECT_EQ(j.at("steps").get<int>(), 4);
  EXPECT_EQ(j.at("network_calls").get<int>(), 5);
  EXPECT_EQ(j.at("allocations_in_loop").get<int64_t>(), 0);
}

// `inspect` lists the samplers with their step ranges, as text and as JSON.
TEST(CliInspect, ListsTheSamplers) {
  auto r = timotion("inspect --json " + shell_quote(env().model));
  ASSERT_EQ(r.code, 0) << r.err;
  const auto j = nlohmann::json::parse(r.out);
  EXPECT_EQ(j.at("samplers"), nlohmann::json({"ddim", "dpmpp-2m"}));
  EXPECT_EQ(j.at("sampler_steps").at("dpmpp-2m"), nlohmann::json({1, 999}));
  EXPECT_EQ(j.at("sampler_steps").at("ddim"), nlohmann::json({1, 1000}));
  r = timotion("inspect " + shell_quote(env().model));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("samplers     ddim (steps 1..1000"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("dpmpp-2m (steps 1..999, K + 1 network calls)"), std::string::npos) << r.out;
}

}  // namespace
