#include "support/cli_failure.h"

#include <regex>
#include <sstream>

namespace tmo::test {

std::string expand(std::string s, const std::vector<std::pair<std::string, std::string>>& values) {
  for (const auto& [key, value] : values)
    for (size_t p; (p = s.find(key)) != std::string::npos;) s.replace(p, key.size(), value);
  return s;
}

std::vector<std::string> error_lines(const std::string& err, const std::string& also_skip) {
  std::vector<std::string> lines;
  std::istringstream in(err);
  for (std::string l; std::getline(in, l);)
    if (l.rfind("note: ", 0) != 0 && (also_skip.empty() || l.find(also_skip) == std::string::npos))
      lines.push_back(l);
  return lines;
}

::testing::AssertionResult fails_with_one_line(const RunResult& r, int code,
                                               const std::string& message,
                                               const std::string& also_skip) {
  const std::vector<std::string> lines = error_lines(r.err, also_skip);
  std::string why;
  if (r.code != code)
    why += "exit code " + std::to_string(r.code) + ", expected " + std::to_string(code) + "; ";
  if (lines.size() != 1) {
    why += std::to_string(lines.size()) + " error lines, expected 1; ";
  } else {
    if (lines[0].rfind("timotion: ", 0) != 0) why += "the line does not start \"timotion: \"; ";
    if (!std::regex_search(lines[0], std::regex(message)))
      why += "the line does not match \"" + message + "\"; ";
  }
  if (why.empty()) return ::testing::AssertionSuccess();
  return ::testing::AssertionFailure() << why << "stderr:\n" << r.err;
}

}  // namespace tmo::test
