// The one error type of the library: a one-line, user-facing message. The CLI prints it as
// "timotion: <message>" and exits 1.
#pragma once
#include <stdexcept>
#include <string>

namespace tmo {

struct Error : std::runtime_error {
  explicit Error(const std::string& msg) : std::runtime_error(msg) {}
};

}  // namespace tmo
