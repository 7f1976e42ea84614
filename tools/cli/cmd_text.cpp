// timotion tokenize / encode: the text side alone.
#include <cstdio>

#include "kernels/error.h"
#include "models/text_encoder.h"
#include "tools/cli/commands.h"
#include "tools/cli/common.h"

namespace tmo::cli {

void add_tokenize(CLI::App& app) {
  auto* sub = app.add_subcommand(
      "tokenize", "print the CLIP token ids of a text: SOT ... EOT, space-separated, no padding");
  static std::string model, text;
  sub->add_option("--model", model,
                  "model file (its CLIP vocabulary); default: the embedded synthetic model");
  sub->add_option("--text", text, "the text, UTF-8 (truncated to the 77-token context)")
      ->required();
  sub->callback([] {
    auto m = load_model(model);
    Tokenizer tok(m->merges());
    std::vector<int32_t> ids = tok.context(text, int(m->config().clip_ctx));
    std::string line;
    for (size_t i = 0; i < ids.size(); ++i) line += (i ? " " : "") + std::to_string(ids[i]);
    std::printf("%s\n", line.c_str());
  });
}

void add_encode(CLI::App& app) {
  auto* sub = app.add_subcommand("encode", "text conditions: CLIP + text layers -> (B, 768) .npy");
  static std::string model, out;
  static std::vector<std::string> texts;
  static int threads = 0;
  sub->add_option("--model", model,
                  "model file (.safetensors); default: the embedded synthetic 'transformer' model");
  sub->add_option("--text", texts, "a prompt, UTF-8 (repeat for a batch of B prompts)")->required();
  sub->add_option("--out", out,
                  "output .npy: the conditions, (B, 768) float32 (for generate/denoise --cond)")
      ->required();
  sub->add_option("--threads", threads, "worker threads, 1 or more (default, 0: all cores)");
  sub->callback([] {
    set_threads(threads);
    check_writable(out, "--out");
    auto m = load_model(model);
    TextEncoder enc(m, int64_t(texts.size()));
    std::vector<float> c = enc.encode(texts);
    write_npy(out, c.data(), {int64_t(texts.size()), enc.width()});
    std::fprintf(stderr, "wrote %s (%zu x %lld)\n", out.c_str(), texts.size(),
                 (long long)enc.width());
  });
}

}  // namespace tmo::cli
