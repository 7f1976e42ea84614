#include "graph/atomic_file.h"

#include <fcntl.h>
#include <limits.h>
#include <sys/random.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <random>

#include "graph/input_file.h"

namespace tmo {

namespace {

std::string label(const std::string& what, const std::string& path) {
  return what.empty() ? path : what + " " + path;
}
std::string why() { return std::strerror(errno); }

// What a destination that is not a regular file gets (one sentence after the label).
std::string refuse(const std::string& lab, mode_t m) {
  if (S_ISDIR(m)) return lab + " is a folder, not a file";
  if (S_ISLNK(m))
    return lab + " is a symbolic link: refusing to replace it (give the path of the file itself)";
  return lab + " is " + file_kind(m) + ", not a regular file: refusing to replace it";
}

uint64_t random64() {
  uint64_t r = 0;
  if (getrandom(&r, sizeof r, 0) == ssize_t(sizeof r)) return r;
  std::random_device rd;
  return (uint64_t(rd()) << 32) ^ rd();
}

std::string temp_name() {
  char b[48];
  std::snprintf(b, sizeof b, ".timotion-%012llx.tmp",
                (unsigned long long)(random64() & 0xffffffffffffull));
  return b;
}

void write_all(int fd, const void* bytes, size_t n, const std::string& lab) {
  const char* p = static_cast<const char*>(bytes);
  while (n > 0) {
    ssize_t w = ::write(fd, p, n < (size_t(1) << 30) ? n : (size_t(1) << 30));
    if (w < 0) {
      if (errno == EINTR) continue;
      throw Error(lab + ": cannot write (" + why() + ")");
    }
    if (w == 0) throw Error(lab + ": cannot write (no progress)");
    p += w;
    n -= size_t(w);
  }
}

std::string real_path(const std::string& p) {
  char* r = ::realpath(p.c_str(), nullptr);
  if (!r) return "";
  std::string s = r;
  std::free(r);
  return s;
}

}  // namespace

OutputSet::~OutputSet() { cleanup(); }

void OutputSet::check_clash(const Out& o) const {
  for (const Out& p : outs_)
    if (p.resolved == o.resolved || (p.exists && o.exists && p.dev == o.dev && p.ino == o.ino))
      throw Error(label(o.what, o.path) + " is the same file as " + label(p.what, p.path));
  for (const In& i : ins_)
    if (i.resolved == o.resolved || (i.has_id && o.exists && i.dev == o.dev && i.ino == o.ino))
      throw Error(label(o.what, o.path) + " would overwrite the input " + label(i.what, i.path));
}

void OutputSet::add_input(const std::string& path, const std::string& what) {
  if (path.empty()) return;
  In i;
  i.path = path;
  i.what = what;
  i.resolved = real_path(path);
  struct stat st;
  if (::stat(path.c_str(), &st) == 0) {
    i.has_id = true;
    i.dev = uint64_t(st.st_dev);
    i.ino = uint64_t(st.st_ino);
  }
  if (i.resolved.empty() && !i.has_id) return;
  for (const Out& o : outs_)
    if ((!i.resolved.empty() && i.resolved == o.resolved) ||
        (i.has_id && o.exists && i.dev == o.dev && i.ino == o.ino))
      throw Error(label(o.what, o.path) + " would overwrite the input " + label(what, path));
  ins_.push_back(std::move(i));
}

int OutputSet::add(const std::string& path, const std::string& what) {
  const std::string lab = label(what, path);
  if (path.empty())
    throw Error((what.empty() ? std::string("output") : what) + ": empty file name");
  Out o;
  o.path = path;
  o.what = what;
  const size_t slash = path.find_last_of('/');
  o.folder = slash == std::string::npos ? "." : slash == 0 ? "/" : path.substr(0, slash);
  o.name = slash == std::string::npos ? path : path.substr(slash + 1);
  if (o.name.empty() || o.name == "." || o.name == "..")
    throw Error(lab + " is a folder, not a file");
  struct stat st;
  if (::stat(o.folder.c_str(), &st) != 0) {
    if (errno == ENOENT || errno == ENOTDIR)
      throw Error(lab + ": folder " + o.folder + " does not exist");
    throw Error(lab + ": folder " + o.folder + " cannot be reached (" + why() + ")");
  }
  if (!S_ISDIR(st.st_mode)) throw Error(lab + ": folder " + o.folder + " does not exist");
  if (::access(o.folder.c_str(), W_OK | X_OK) != 0)
    throw Error(lab + ": folder " + o.folder + " is not writable (" + why() + ")");
  long name_max = ::pathconf(o.folder.c_str(), _PC_NAME_MAX);
  if (name_max <= 0) name_max = NAME_MAX;
  if (o.name.size() > size_t(name_max))
    throw Error(lab + ": the file name is " + std::to_string(o.name.size()) +
                " bytes long, more than the " + std::to_string(name_max) + " its folder allows");
  const std::string rf = real_path(o.folder);
  if (rf.empty()) throw Error(lab + ": folder " + o.folder + " cannot be resolved (" + why() + ")");
  o.resolved = (rf == "/" ? "" : rf) + "/" + o.name;
  if (o.resolved.size() >= PATH_MAX)
    throw Error(lab + ": the path is longer than the system's limit of " +
                std::to_string(PATH_MAX) + " bytes");
  if (::lstat(path.c_str(), &st) == 0) {
    if (!S_ISREG(st.st_mode)) throw Error(refuse(lab, st.st_mode));
    o.exists = true;
    o.dev = uint64_t(st.st_dev);
    o.ino = uint64_t(st.st_ino);
  } else if (errno != ENOENT) {
    throw Error(lab + ": cannot be checked (" + why() + ")");
  }
  check_clash(o);
  o.dir_fd = ::open(o.folder.c_str(), O_RDONLY | O_DIRECTORY | O_CLOEXEC);
  if (o.dir_fd < 0) throw Error(lab + ": folder " + o.folder + " cannot be opened (" + why() + ")");
  outs_.push_back(std::move(o));
  return int(outs_.size() - 1);
}

void OutputSet::write(int i, const void* bytes, size_t n) {
  Out& o = outs_.at(size_t(i));
  const std::string lab = label(o.what, o.path);
  if (o.fd >= 0 || o.placed) throw Error(lab + ": written twice");
  int fd = ::openat(o.dir_fd, ".", O_TMPFILE | O_RDWR | O_CLOEXEC, 0666);
  if (fd >= 0) {
    o.anonymous = true;
  } else if (errno == EOPNOTSUPP || errno == EISDIR || errno == EINVAL || errno == ENOENT) {
    // No O_TMPFILE here: a fresh name nothing can be pre-placed at (O_EXCL fails on anything
    // that exists, a symbolic link included).
    for (int attempt = 0; attempt < 100 && fd < 0; ++attempt) {
      std::string t = temp_name();
      fd = ::openat(o.dir_fd, t.c_str(), O_CREAT | O_EXCL | O_RDWR | O_NOFOLLOW | O_CLOEXEC, 0666);
      if (fd >= 0)
        o.temp = t;
      else if (errno != EEXIST)
        break;
    }
  }
  if (fd < 0)
    throw Error(lab + ": cannot create a temporary file in " + o.folder + " (" + why() + ")");
  o.fd = fd;
  try {
    write_all(fd, bytes, n, lab);
    struct stat st;
    if (::fstat(fd, &st) != 0) throw Error(lab + ": cannot write (" + why() + ")");
    o.tmp_dev = uint64_t(st.st_dev);
    o.tmp_ino = uint64_t(st.st_ino);
  } catch (...) {
    ::close(o.fd);
    o.fd = -1;
    if (!o.temp.empty()) ::unlinkat(o.dir_fd, o.temp.c_str(), 0);
    o.temp.clear();
    throw;
  }
}

// Gives an O_TMPFILE temporary a fresh name in its folder (linkat never follows a symbolic
// link at the new name, and fails on anything that exists there).
void OutputSet::name_temporary(Out& o) {
  const std::string lab = label(o.what, o.path);
  char proc[64];
  std::snprintf(proc, sizeof proc, "/proc/self/fd/%d", o.fd);
  for (int attempt = 0; attempt < 100; ++attempt) {
    std::string t = temp_name();
    int rc = ::linkat(AT_FDCWD, proc, o.dir_fd, t.c_str(), AT_SYMLINK_FOLLOW);
    if (rc != 0 && errno != EEXIST) rc = ::linkat(o.fd, "", o.dir_fd, t.c_str(), AT_EMPTY_PATH);
    if (rc == 0) {
      o.temp = t;
      o.anonymous = false;
      return;
    }
    if (errno == EEXIST) continue;
    // Neither /proc nor the capability AT_EMPTY_PATH needs: copy into a named temporary.
    int fd =
        ::openat(o.dir_fd, t.c_str(), O_CREAT | O_EXCL | O_RDWR | O_NOFOLLOW | O_CLOEXEC, 0666);
    if (fd < 0) {
      if (errno == EEXIST) continue;
      throw Error(lab + ": cannot create a temporary file in " + o.folder + " (" + why() + ")");
    }
    o.temp = t;
    char buf[1 << 16];
    for (off_t off = 0;;) {
      ssize_t r = ::pread(o.fd, buf, sizeof buf, off);
      if (r < 0 && errno == EINTR) continue;
      if (r < 0) throw Error(lab + ": cannot write (" + why() + ")");
      if (r == 0) break;
      try {
        write_all(fd, buf, size_t(r), lab);
      } catch (...) {
        ::close(fd);
        throw;
      }
      off += r;
    }
    struct stat st;
    ::fstat(fd, &st);
    ::close(o.fd);
    o.fd = fd;
    o.tmp_dev = uint64_t(st.st_dev);
    o.tmp_ino = uint64_t(st.st_ino);
    o.anonymous = false;
    return;
  }
  throw Error(lab + ": cannot name a temporary file in " + o.folder);
}

void OutputSet::commit() {
  try {
    for (Out& o : outs_)
      if (o.fd >= 0 && o.anonymous) name_temporary(o);
    for (Out& o : outs_) {
      if (o.fd < 0) continue;
      const int rc = ::close(o.fd);
      o.fd = -1;
      if (rc != 0) throw Error(label(o.what, o.path) + ": cannot write (" + why() + ")");
    }
    // Every destination is still a regular file or absent, then all are renamed.
    for (Out& o : outs_) {
      if (o.temp.empty()) continue;
      struct stat st;
      if (::fstatat(o.dir_fd, o.name.c_str(), &st, AT_SYMLINK_NOFOLLOW) == 0 &&
          !S_ISREG(st.st_mode))
        throw Error(refuse(label(o.what, o.path), st.st_mode));
    }
    for (Out& o : outs_) {
      if (o.temp.empty()) continue;
      if (::renameat(o.dir_fd, o.temp.c_str(), o.dir_fd, o.name.c_str()) != 0)
        throw Error(label(o.what, o.path) + ": cannot put in place (" + why() + ")");
      o.temp.clear();
      o.placed = true;
    }
  } catch (...) {
    // None or all: remove what this set placed (if it is still the file it wrote).
    for (Out& o : outs_) {
      if (!o.placed) continue;
      struct stat st;
      if (::fstatat(o.dir_fd, o.name.c_str(), &st, AT_SYMLINK_NOFOLLOW) == 0 &&
          uint64_t(st.st_dev) == o.tmp_dev && uint64_t(st.st_ino) == o.tmp_ino)
        ::unlinkat(o.dir_fd, o.name.c_str(), 0);
      o.placed = false;
    }
    cleanup();
    throw;
  }
  cleanup();
}

void OutputSet::cleanup() noexcept {
  for (Out& o : outs_) {
    if (o.fd >= 0) ::close(o.fd);
    o.fd = -1;
    if (!o.temp.empty() && o.dir_fd >= 0) ::unlinkat(o.dir_fd, o.temp.c_str(), 0);
    o.temp.clear();
    if (o.dir_fd >= 0) ::close(o.dir_fd);
    o.dir_fd = -1;
  }
}

void write_file_atomic(const std::string& path, const void* bytes, size_t n,
                       const std::string& what) {
  OutputSet s;
  int i = s.add(path, what);
  s.write(i, bytes, n);
  s.commit();
}

}  // namespace tmo
