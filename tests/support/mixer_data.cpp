#include "support/mixer_data.h"

#include <filesystem>

#include "support/support.h"

namespace fs = std::filesystem;

namespace tmo::test {

const std::vector<std::string>& mixer_golden_names() {
  static const std::vector<std::string> names = {"rwkv-causal", "rwkv-shift2", "rwkv-nolpa",
                                                 "mamba-causal", "mamba-nolpa"};
  return names;
}

std::string mixer_golden_dir(const std::string& name, std::string* why) {
  auto fail = [&](const std::string& m) {
    if (why) *why = m;
    return std::string();
  };
  std::string root = bin_dir() + "/../mixer-golden";
  std::string dir = root + "/" + name;
  std::string shared = shared_dir();
  if (shared.empty()) return fail("../shared is absent (set TIMOTION_SHARED): no vocabulary");
  if (run("/usr/bin/python3 -c 'import torch, numpy'").code != 0)
    return fail("/usr/bin/python3 with torch and numpy is not available");
  // The generator is a no-op when the folder is up to date (it records a hash of the
  // reference sources) and locks per folder, so parallel tests are safe.
  RunResult r = run("/usr/bin/python3 " +
                    shell_quote(source_dir() + "/tools/reference/make_mixer_checkpoints.py") +
                    " --out " + shell_quote(root) + " --only " + shell_quote(name) + " --vocab " +
                    shell_quote(shared + "/data/clip/bpe_simple_vocab_16e6.txt.gz"));
  std::error_code ec;
  if (r.code != 0 || !fs::exists(dir + "/meta.json", ec)) {
    ADD_FAILURE() << "make_mixer_checkpoints.py failed for " << name << ":\n" << r.err;
    return fail("generation failed");
  }
  return fs::canonical(dir, ec).string();
}

}  // namespace tmo::test
