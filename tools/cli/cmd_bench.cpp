// timotion bench: one full sample and one network call, timed; GFLOP/s, peak memory, and the
// heap allocations made inside the sampling loop (must be 0).
#include <sys/resource.h>

#include <cstdio>
#include <cstdlib>
#include <omp.h>

#include <nlohmann/json.hpp>

#include "diffusion/clock.h"
#include "diffusion/rng.h"
#include "diffusion/sampler.h"
#include "kernels/scratch.h"
#include "kernels/error.h"
#include "kernels/kernels.h"
#include "models/sizes.h"
#include "tools/cli/alloc_count.h"
#include "tools/cli/commands.h"
#include "tools/cli/common.h"

namespace tmo::cli {

using diff::now_s;

void add_bench(CLI::App& app) {
  auto* sub = app.add_subcommand(
      "bench", "time one full sample (ddim or dpmpp-2m, with CFG) and one network call");
  static std::string model, preset, precision = "fp32", matmul = "native", sampler = "ddim";
  static int frames = 210, steps = 50, threads = 0;
  static bool json = false, profile = false;
  auto* om = sub->add_option("--model", model, "model file (.safetensors)")->check(non_empty());
  auto* op =
      sub->add_option("--preset", preset,
                      "a synthetic preset instead (transformer, rwkv, mamba, intergen, tiny-*)");
  om->excludes(op);
  sub->add_option("--frames", frames, "frames per motion, 1 to " + std::to_string(tmo::kMaxFrames))
      ->capture_default_str();
  sub->add_option("--steps", steps,
                  "steps K (ddim: the official ddimK schedule; dpmpp-2m: 1 to 999, K + 1 calls)")
      ->capture_default_str();
  add_sampler_option(sub, sampler);
  sub->add_option("--threads", threads, "worker threads, 1 to 4096 (default, 0: all cores)");
  sub->add_option("--precision", precision,
                  "fp32 | bf16: precision of matrix products (weights and inputs; bf16 also "
                  "runs attention in bf16 on CPUs with AVX512-BF16)")
      ->capture_default_str();
  sub->add_flag("--json", json,
                "print one JSON object on stdout (seconds_per_sample, seconds_per_call, ...)");
  sub->add_option("--matmul", matmul, "matrix products: native or onednn (for comparison)")
      ->capture_default_str();
  sub->add_flag("--profile", profile, "per-op time table of the sampling run (stderr)");
  sub->callback([] {
    set_threads(threads);
    check_frames(frames);
    const diff::SamplerKind kind = check_sampler_args(sampler, steps, nullptr, 0.0);
    auto opt = compile_options(precision, profile, matmul);
    if (model.empty() && preset.empty()) throw UsageError("give --model M or --preset NAME");
    if (!preset.empty()) check_preset(preset);
    auto m = model.empty() ? load_preset(preset, 0) : load_model(model);
    const int64_t T = frames, F = 2 * m->config().motion_dim, W = m->config().clip_width;
    check_memory(*m, 1, T, steps, true, false);
    double t0 = now_s();
    diff::Sampler s(m, 1, T, steps, true, opt, kind);
    const int calls = s.network_calls();
    double compile_s = now_s() - t0;
    std::vector<float> cond(static_cast<size_t>(W)), x(static_cast<size_t>(T * F)), out(x.size());
    diff::Rng rng(1);
    rng.normal(cond.data(), W);
    rng.normal(x.data(), int64_t(x.size()));
    // one network call as the sampler makes it (after a warm-up call that also fills the
    // embedding table for this step)
    const int32_t tmid = s.schedule().steps[s.schedule().steps.size() / 2];
    s.predict_x0(x.data(), tmid, 3.5, out.data());
    t0 = now_s();
    s.predict_x0(x.data(), tmid, 3.5, out.data());
    double call_s = now_s() - t0;
    s.net().program().reset_stats();
    s.net().embed_program().reset_stats();
    const int64_t runs0 = s.net().embed_runs();
    diff::SampleOptions so;
    so.progress = [](int, int) { return true; };
    alloc::reset();
    alloc::enable(true);
    t0 = now_s();
    s.sample(cond.data(), x.data(), out.data(), so);
    double sample_s = now_s() - t0;
    alloc::enable(false);
    uint64_t allocs = alloc::count();
    const int64_t embed_runs = s.net().embed_runs() - runs0;
    double flops = s.net().program().flops_per_run() * calls +
                   s.net().embed_program().flops_per_run() * double(embed_runs);
    // the machine's float32 FMA peak on the same threads, measured now (0 without AVX-512);
    // for bf16 products on VDPBF16PS also that instruction's peak, their bound (not probed for
    // AMX tiles or the emulated path: 0)
    const double peak = k::peak_fma_flops(omp_get_max_threads());
    const std::string kernel = s.net().program().matmul_kernel();
    const bool on_dot = precision == "bf16" && kernel.find("avx512bf16") != std::string::npos;
    const double peak_dot = on_dot ? k::peak_bf16_dot_flops(omp_get_max_threads()) : 0.0;
    struct rusage ru;
    getrusage(RUSAGE_SELF, &ru);
    const long long rss = (long long)ru.ru_maxrss * 1024;
    const int nthreads = omp_get_max_threads();
    const std::string src = model.empty() ? "preset:" + preset : model;
    // `kernel`: the matrix-product kernel compiled in (chosen from precision, CPU and TIMOTION_AMX)
    // what the kernels hold outside the arena: the products' bf16 input copies
    const size_t kbuf =
        s.net().program().kernel_buffer_bytes() + s.net().embed_program().kernel_buffer_bytes();
    if (profile) print_profile({&s.net().program(), &s.net().embed_program()}, sample_s, calls);
    if (json) {
      // printf's rounding of each figure, kept as numbers (the fields in this order)
      auto fixed = [](double v, int digits) {
        char b[64];
        std::snprintf(b, sizeof b, "%.*f", digits, v);
        return std::strtod(b, nullptr);
      };
      nlohmann::ordered_json j;
      j["model"] = src;
      j["arch"] = to_string(m->config().arch);
      j["mixer"] = to_string(m->config().mixer);
      j["seconds_per_sample"] = fixed(sample_s, 4);
      j["seconds_per_call"] = fixed(call_s, 5);
      j["gflops_per_second"] = fixed(flops / sample_s * 1e-9, 2);
      j["gflop_per_sample"] = fixed(flops * 1e-9, 2);
      j["peak_rss_bytes"] = rss;
      j["allocations_in_loop"] = allocs;
      j["allocation_hooks"] = alloc::hooks_active();
      j["arena_bytes"] = s.net().program().arena_bytes();
      j["naive_bytes"] = s.net().program().naive_bytes();
      j["kernel_buffer_bytes"] = kbuf;
      j["thread_scratch_bytes"] = k::thread_scratch_bytes();
      j["packed_weight_bytes"] = m->packs().bytes();
      j["compile_seconds"] = fixed(compile_s, 3);
      j["threads"] = nthreads;
      j["precision"] = precision;
      j["matmul"] = matmul;
      j["frames"] = frames;
      j["steps"] = steps;
      j["sampler"] = diff::sampler_name(kind);
      j["network_calls"] = calls;
      j["matmul_kernel"] = kernel;
      j["peak_fma_gflops"] = fixed(peak * 1e-9, 1);
      j["fraction_of_peak_fma"] = fixed(peak > 0 ? flops / sample_s / peak : 0.0, 3);
      j["peak_bf16_dot_gflops"] = fixed(peak_dot * 1e-9, 1);
      j["fraction_of_peak_bf16_dot"] = fixed(peak_dot > 0 ? flops / sample_s / peak_dot : 0.0, 3);
      std::printf("%s\n", j.dump().c_str());
    } else {
      std::printf("model            %s (%s, %s)\n", printable(src).c_str(),
                  to_string(m->config().arch), to_string(m->config().mixer));
      std::printf("frames, steps    %d, %d of %s: %d network calls (CFG: network batch 2)\n",
                  frames, steps, diff::sampler_name(kind), calls);
      std::printf("threads          %d, precision %s (matrix products: %s)\n", nthreads,
                  precision.c_str(), kernel.c_str());
      std::printf("one sample       %.3f s   (%.1f GFLOP, %.1f GFLOP/s)\n", sample_s, flops * 1e-9,
                  flops / sample_s * 1e-9);
      if (peak > 0 && on_dot)  // most of the FLOPs are bf16 products: not a fraction of this
        std::printf("peak_fma         %.1f GFLOP/s on %d threads (the f32 work's bound)\n",
                    peak * 1e-9, nthreads);
      else if (peak > 0)
        std::printf(
            "peak_fma         %.1f GFLOP/s on %d threads: the sample runs at %.0f %% of it\n",
            peak * 1e-9, nthreads, 100 * flops / sample_s / peak);
      if (peak_dot > 0)
        std::printf(
            "peak_bf16_dot    %.1f GFLOP/s on %d threads (VDPBF16PS, the bf16 products' bound): "
            "the sample runs at %.0f %% of it\n",
            peak_dot * 1e-9, nthreads, 100 * flops / sample_s / peak_dot);
      std::printf("one network call %.4f s\n", call_s);
      std::printf("compile          %.3f s\n", compile_s);
      std::printf("arena            %.1f MiB (naive sum %.1f MiB)\n",
                  s.net().program().arena_bytes() / 1048576.0,
                  s.net().program().naive_bytes() / 1048576.0);
      std::printf(
          "beside the arena %.1f MiB bf16 activation copies, %.1f MiB kernels' per-thread "
          "scratch, %.1f MiB packed weights (the model's)\n",
          kbuf / 1048576.0, k::thread_scratch_bytes() / 1048576.0, m->packs().bytes() / 1048576.0);
      std::printf("peak RSS         %.1f MiB\n", rss / 1048576.0);
      std::printf("allocations in sampling loop: %llu%s\n", (unsigned long long)allocs,
                  alloc::hooks_active() ? "" : " (hooks off in this build)");
    }
  });
}

}  // namespace tmo::cli
