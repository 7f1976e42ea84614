#include "graph/input_file.h"

#include <fcntl.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstring>

namespace tmo {

const char* file_kind(unsigned mode) {
  const mode_t m = mode_t(mode);
  if (S_ISDIR(m)) return "a folder";
  if (S_ISLNK(m)) return "a symbolic link";
  if (S_ISFIFO(m)) return "a FIFO";
  if (S_ISCHR(m)) return "a character device";
  if (S_ISBLK(m)) return "a block device";
  if (S_ISSOCK(m)) return "a socket";
  return "a special file";
}

InputFile::InputFile(const std::string& path, const std::string& what)
    : label_(what.empty() ? path : what + " " + path) {
  if (path.empty()) throw Error((what.empty() ? std::string("input") : what) + ": empty file name");
  fd_ = ::open(path.c_str(), O_RDONLY | O_NONBLOCK | O_CLOEXEC | O_NOCTTY);
  if (fd_ < 0) throw Error(label_ + ": cannot open for reading (" + std::strerror(errno) + ")");
  struct stat st;
  if (::fstat(fd_, &st) != 0) {
    const int e = errno;
    ::close(fd_);
    throw Error(label_ + ": cannot open for reading (" + std::strerror(e) + ")");
  }
  if (!S_ISREG(st.st_mode)) {
    ::close(fd_);
    throw Error(label_ + ": not a regular file (" + file_kind(st.st_mode) + ")");
  }
  // Regular files ignore O_NONBLOCK; clear it anyway so reads are plain blocking reads.
  int fl = ::fcntl(fd_, F_GETFL);
  if (fl >= 0) ::fcntl(fd_, F_SETFL, fl & ~O_NONBLOCK);
  size_ = uint64_t(st.st_size);
}

InputFile::~InputFile() {
  if (fd_ >= 0) ::close(fd_);
}

void InputFile::read_at(void* dst, size_t n, uint64_t off) const {
  char* p = static_cast<char*>(dst);
  while (n > 0) {
    ssize_t r = ::pread(fd_, p, n < (size_t(1) << 30) ? n : (size_t(1) << 30), off_t(off));
    if (r < 0 && errno == EINTR) continue;
    if (r < 0) throw Error(label_ + ": read failed (" + std::strerror(errno) + ")");
    if (r == 0) throw Error(label_ + ": read failed (the file is shorter than it was)");
    p += r;
    n -= size_t(r);
    off += uint64_t(r);
  }
}

std::vector<uint8_t> InputFile::read_all(uint64_t max_bytes) const {
  if (size_ > max_bytes)
    throw Error(label_ + ": " + std::to_string(size_) + " bytes, more than the " +
                std::to_string(max_bytes) + " expected");
  std::vector<uint8_t> b(static_cast<size_t>(size_));
  if (!b.empty()) read_at(b.data(), b.size(), 0);
  return b;
}

}  // namespace tmo
