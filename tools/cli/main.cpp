// timotion: two-person text-to-motion diffusion (TIMotion, InterGen) on the CPU.
#include <cstdio>
#include <exception>

#include "kernels/error.h"
#include "tools/cli/commands.h"

#ifndef TIMOTION_VERSION
#define TIMOTION_VERSION "dev"
#endif

namespace tmo::cli {

struct NotBuilt : Error {
  using Error::Error;
};

void add_not_built(CLI::App& app, const char* name, const char* what, const char* issue) {
  auto* sub = app.add_subcommand(name, std::string(what) + " (not built yet)");
  sub->allow_extras();
  std::string n = name, i = issue;
  sub->callback([n, i] { throw NotBuilt(n + " is not implemented yet (" + i + ")"); });
}

}  // namespace tmo::cli

int main(int argc, char** argv) {
  CLI::App app{
      "timotion " TIMOTION_VERSION
      ": two-person text-to-motion diffusion on the CPU (TIMotion, InterGen).\n"
      "Runs converted official checkpoints (tools/convert_checkpoint.py) or synthetic models\n"
      "(make-model). Arrays are .npy files. See README.md for the model-file format.",
      "timotion"};
  app.set_version_flag("--version", "timotion " TIMOTION_VERSION);
  app.require_subcommand(1);
  tmo::cli::add_inspect(app);
  tmo::cli::add_make_model(app);
  tmo::cli::add_tokenize(app);
  tmo::cli::add_encode(app);
  tmo::cli::add_denoise(app);
  tmo::cli::add_generate(app);
  tmo::cli::add_inbetween(app);
  tmo::cli::add_bench(app);
  try {
    app.parse(argc, argv);
  } catch (const CLI::CallForHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForAllHelp& e) {
    return app.exit(e);
  } catch (const CLI::CallForVersion& e) {
    return app.exit(e);
  } catch (const CLI::ParseError& e) {
    std::fprintf(stderr, "timotion: %s (see timotion --help)\n", e.what());
    return 2;
  } catch (const tmo::Error& e) {
    std::fprintf(stderr, "timotion: %s\n", e.what());
    return 1;
  } catch (const std::bad_alloc&) {
    std::fprintf(stderr, "timotion: out of memory\n");
    return 1;
  } catch (const std::exception& e) {
    std::fprintf(stderr, "timotion: %s\n", e.what());
    return 1;
  }
  return 0;
}
