// The CLI's failure contract as the e2e error tables check it (../shared/spec/interface.md): a
// failing run exits 1 (2 for bad usage) and prints ONE line on stderr, "timotion: ...".
#pragma once
#include <gtest/gtest.h>

#include <string>
#include <utility>
#include <vector>

#include "support/support.h"

namespace tmo::test {

// s with every occurrence of each placeholder (such as "{M}") replaced by its value, in order.
std::string expand(std::string s, const std::vector<std::pair<std::string, std::string>>& values);

// The lines of stderr but the notes ("note: ...", which synthetic models print) and, when
// `also_skip` is not empty, the lines that contain it.
std::vector<std::string> error_lines(const std::string& err, const std::string& also_skip = "");

// r exited `code` and printed exactly one error line (error_lines), which starts "timotion: "
// and matches the regex `message` (std::regex_search).
::testing::AssertionResult fails_with_one_line(const RunResult& r, int code,
                                               const std::string& message,
                                               const std::string& also_skip = "");

}  // namespace tmo::test
