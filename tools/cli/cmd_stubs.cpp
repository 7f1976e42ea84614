// Subcommands whose implementation has not landed yet. Each moves to its own cmd_*.cpp.
#include "tools/cli/commands.h"

namespace tmo::cli {

void add_inspect(CLI::App& app) {
  add_not_built(app, "inspect", "show a model file's architecture and sizes", "issue 3");
}
void add_make_model(CLI::App& app) {
  add_not_built(app, "make-model", "write a synthetic model with random weights", "issue 3");
}

}  // namespace tmo::cli
