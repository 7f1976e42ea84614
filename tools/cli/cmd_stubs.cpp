// Subcommands whose implementation has not landed yet. Each moves to its own cmd_*.cpp.
#include "tools/cli/commands.h"

namespace tmo::cli {

void add_tokenize(CLI::App& app) {
  add_not_built(app, "tokenize", "print CLIP token ids of a text", "issue 6");
}
void add_encode(CLI::App& app) {
  add_not_built(app, "encode", "text conditions (B, 768)", "issue 6");
}
void add_denoise(CLI::App& app) { add_not_built(app, "denoise", "one network call", "issue 7"); }
void add_generate(CLI::App& app) {
  add_not_built(app, "generate", "text to two-person motion", "issue 8");
}
void add_inbetween(CLI::App& app) {
  add_not_built(app, "inbetween", "motion in-betweening", "issue 8");
}
void add_bench(CLI::App& app) {
  add_not_built(app, "bench", "time one sample and one network call", "issue 10");
}

}  // namespace tmo::cli
