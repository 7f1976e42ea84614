// Reading outside files safely: opened without blocking (a FIFO would otherwise wait for a
// writer forever), then fstat-checked, so that only regular files are read; sizes are known
// before anything is read, and every read is exact.
#pragma once
#include <cstddef>
#include <cstdint>
#include <string>
#include <vector>

#include "kernels/error.h"

namespace tmo {

// What a non-regular file is, with its article: "a folder", "a FIFO", "a character device",
// "a symbolic link", ... (st_mode), for the messages that refuse it.
const char* file_kind(unsigned mode);

class InputFile {
 public:
  // Throws tmo::Error "<what> <path>: cannot open for reading (<strerror>)" or
  // "<what> <path>: not a regular file (a folder)" (FIFO, device, socket, ...).
  explicit InputFile(const std::string& path, const std::string& what = "");
  ~InputFile();
  InputFile(const InputFile&) = delete;
  InputFile& operator=(const InputFile&) = delete;

  int fd() const { return fd_; }
  uint64_t size() const { return size_; }
  const std::string& label() const { return label_; }  // "<what> <path>"
  // Exactly n bytes at offset off (throws on a short read, naming the OS's reason).
  void read_at(void* dst, size_t n, uint64_t off) const;
  // The whole file; throws if it is larger than max_bytes.
  std::vector<uint8_t> read_all(uint64_t max_bytes = UINT64_MAX) const;

 private:
  int fd_ = -1;
  uint64_t size_ = 0;
  std::string label_;
};

}  // namespace tmo
