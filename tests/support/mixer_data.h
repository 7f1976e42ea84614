// Conformance data for the RWKV / Mamba configurations the shared goldens lack (rwkv causal,
// rwkv shift 2, rwkv without LPA, mamba causal, mamba without LPA), made on first use by
// tools/reference/make_mixer_checkpoints.py (the project's PyTorch reference, deterministic
// seeds) into <build>/mixer-golden/<name>/, in the layout of ../shared/golden/<model>/.
#pragma once
#include <string>
#include <vector>

namespace tmo::test {

// The names make_mixer_checkpoints.py knows.
const std::vector<std::string>& mixer_golden_names();
// <build>/mixer-golden/<name>, generated if missing; empty (with `why` set) when it cannot be
// made here: no /usr/bin/python3 with torch, or no ../shared vocabulary.
std::string mixer_golden_dir(const std::string& name, std::string* why = nullptr);

#define TMO_REQUIRE_MIXER_GOLDEN(var, name)                          \
  std::string var##_why;                                             \
  std::string var = ::tmo::test::mixer_golden_dir(name, &var##_why); \
  if (var.empty()) GTEST_SKIP() << "mixer golden " << name << ": " << var##_why;

}  // namespace tmo::test
