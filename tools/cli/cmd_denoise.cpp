// timotion denoise: one network call (x0 prediction), optionally CFG-combined.
#include <cstdio>
#include <cstring>

#include "kernels/error.h"
#include "models/denoiser.h"
#include "models/sizes.h"
#include "tools/cli/commands.h"
#include "tools/cli/common.h"

namespace tmo::cli {

void add_denoise(CLI::App& app) {
  auto* sub = app.add_subcommand("denoise", "one denoiser call: x0 = net(x, t, cond), (B, T, 524)");
  static std::string model, xs, ts, cs, out, precision = "fp32";
  static double cfg = -1;
  static int threads = 0;
  sub->add_option("--model", model,
                  "model file (.safetensors); default: the embedded synthetic 'transformer' model")
      ->check(non_empty());
  sub->add_option("--x", xs,
                  "noisy normalized motion x_t, (B, T, 524) float32 .npy (B: 1 to 256, T: 1 to " +
                      std::to_string(tmo::kMaxFrames) + " frames)")
      ->required()
      ->check(non_empty());
  sub->add_option("--t", ts, "timesteps, (B) int32 .npy, on the training scale 0..999")
      ->required()
      ->check(non_empty());
  sub->add_option("--cond", cs, "text conditions, (B, 768) float32 .npy (from encode)")
      ->required()
      ->check(non_empty());
  static CLI::Option* cfg_opt = sub->add_option(
      "--cfg", cfg,
      "CFG weight s, 0 to 100: write s*net(x,t,cond) + (1-s)*net(x,t,0) (default: the plain "
      "conditional x0)");
  sub->add_option("--out", out, "output .npy: the x0 prediction, (B, T, 524) float32, normalized")
      ->required()
      ->check(non_empty());
  sub->add_option("--threads", threads, "worker threads, 1 to 4096 (default, 0: all cores)");
  sub->add_option("--precision", precision,
                  "fp32 | bf16: precision of matrix products (weights and inputs; bf16 also "
                  "runs attention in bf16 on CPUs with AVX512-BF16)")
      ->capture_default_str();
  sub->callback([] {
    set_threads(threads);
    const bool use_cfg = cfg_opt->count() > 0;
    if (use_cfg) check_cfg(cfg);
    const g::CompileOptions copt = compile_options(precision, false);
    OutputSet outs;
    for (auto [path, what] : {std::pair<const std::string*, const char*>{&model, "--model"},
                              {&xs, "--x"},
                              {&ts, "--t"},
                              {&cs, "--cond"}})
      outs.add_input(*path, what);
    const int oi = outs.add(out, "--out");
    auto m = load_model(model);
    const int64_t F = 2 * m->config().motion_dim;
    NpyArray x = read_f32(xs, {-1, -1, F}, "--x", {diff::kMaxBatch, diff::kMaxFrames});
    require_finite(x, "--x " + xs);
    const int64_t B = x.shape[0], T = x.shape[1];
    NpyArray t = read_npy(
        ts,
        [&](const NpyHeader& h) {
          if (!h.is_int || h.shape.size() != 1 || h.shape[0] != B)
            throw Error("--t " + ts + ": expected " + std::to_string(B) +
                        " integer timesteps, got " + h.shape_str() + (h.is_int ? "" : " floats"));
        },
        "--t");
    for (int32_t v : t.i32)
      if (v < 0 || v >= m->config().train_steps)
        throw Error("--t " + ts + ": timestep " + std::to_string(v) + " outside 0..999");
    NpyArray c = read_f32(cs, {B, m->config().clip_width}, "--cond");
    require_finite(c, "--cond " + cs);
    const int64_t nb = use_cfg ? 2 * B : B, W = m->config().clip_width;
    check_memory(*m, B, T, 1, use_cfg, false);
    Denoiser net(m, nb, T, copt);
    const size_t n = size_t(B * T * F);
    std::memcpy(net.x(), x.f32.data(), n * sizeof(float));
    std::vector<int32_t> tt(static_cast<size_t>(nb));
    for (int64_t b = 0; b < nb; ++b) tt[size_t(b)] = t.i32[size_t(b % B)];
    std::memcpy(net.cond(), c.f32.data(), size_t(B * W) * sizeof(float));
    if (use_cfg) {
      std::memcpy(net.x() + n, x.f32.data(), n * sizeof(float));
      std::memset(net.cond() + B * W, 0, size_t(B * W) * sizeof(float));
    }
    net.set_timesteps(tt.data());
    net.run();
    std::vector<float> y(static_cast<size_t>(nb * T * F));
    net.read(y.data());
    if (use_cfg) {
      const float s = float(cfg), r = float(1.0 - cfg);
      for (size_t i = 0; i < n; ++i) y[i] = s * y[i] + r * y[n + i];
    }
    require_finite(y.data(), size_t(B * T * F), "the prediction");
    std::vector<uint8_t> bytes = npy_bytes(y.data(), {B, T, F});
    outs.write(oi, bytes.data(), bytes.size());
    outs.commit();
  });
}

}  // namespace tmo::cli
