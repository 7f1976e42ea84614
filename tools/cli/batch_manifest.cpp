#include "tools/cli/batch_manifest.h"

#include <dirent.h>
#include <fcntl.h>
#include <sys/file.h>
#include <sys/stat.h>
#include <unistd.h>

#include <cerrno>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <memory>
#include <nlohmann/json.hpp>

#include "graph/npy.h"
#include "kernels/error.h"
#include "tools/cli/sha256.h"

namespace tmo::cli::batch {

using nlohmann::json;
namespace fs = std::filesystem;

namespace {

std::string sys_error() { return std::strerror(errno); }

bool is_hex64(const std::string& s) {
  if (s.size() != 64) return false;
  for (char c : s)
    if (!((c >= '0' && c <= '9') || (c >= 'a' && c <= 'f'))) return false;
  return true;
}

// Writes all of [p, p + n) to fd (retrying short writes); false on error.
bool write_all(int fd, const char* p, size_t n) {
  while (n > 0) {
    ssize_t w = ::write(fd, p, n);
    if (w < 0 && errno == EINTR) continue;
    if (w <= 0) return false;
    p += w;
    n -= size_t(w);
  }
  return true;
}

std::string folder_of(const std::string& path) {
  fs::path p(path);
  return p.has_parent_path() ? p.parent_path().string() : std::string(".");
}

// The text of a bounded file; "" with exists = false when it is absent.
std::string read_bounded(const std::string& path, int64_t max, bool& exists) {
  exists = false;
  std::unique_ptr<FILE, int (*)(FILE*)> f(std::fopen(path.c_str(), "rb"), &std::fclose);
  if (!f) {
    if (errno == ENOENT) return "";
    throw Error(path + ": cannot open (" + sys_error() + ")");
  }
  exists = true;
  std::string text;
  char buf[1 << 16];
  for (;;) {
    size_t got = std::fread(buf, 1, sizeof buf, f.get());
    text.append(buf, got);
    if (int64_t(text.size()) > max)
      throw Error(path + ": larger than " + std::to_string(max >> 20) + " MiB");
    if (got < sizeof buf) break;
  }
  if (std::ferror(f.get())) throw Error(path + ": read failed");
  return text;
}

}  // namespace

std::string record_json(const Record& r) {
  // nlohmann's json orders keys alphabetically; ordered_json keeps this (readable) order.
  nlohmann::ordered_json o;
  o["id"] = r.id;
  o["k"] = r.k;
  o["seed"] = std::to_string(r.seed);
  o["frames"] = r.frames;
  o["text"] = r.text;
  put_sampling(o, r.sampling);
  o["files"] = nlohmann::ordered_json::array();
  for (const OutFile& f : r.files) {
    nlohmann::ordered_json e;
    e["path"] = f.path;
    e["sha256"] = f.sha256;
    o["files"].push_back(e);
  }
  o["seconds"] = double(int64_t(r.seconds * 1000 + 0.5)) / 1000;
  return o.dump(-1, ' ', false, json::error_handler_t::strict);
}

Record parse_record(std::string_view line, const std::string& where) {
  json j;
  try {
    j = json::parse(line);
  } catch (const json::parse_error&) {
    throw Error(where + ": not a manifest record (not valid JSON)");
  }
  auto bad = [&](const char* what) -> Error {
    return Error(where + ": not a manifest record (" + what + ")");
  };
  if (!j.is_object()) throw bad("not an object");
  auto str = [&](const char* k) -> std::string {
    if (!j.contains(k) || !j[k].is_string()) throw bad(k);
    return j[k].get<std::string>();
  };
  auto integer = [&](const char* k, int64_t lo, int64_t hi) -> int64_t {
    if (!j.contains(k) || !j[k].is_number_integer()) throw bad(k);
    if (j[k].is_number_unsigned() && j[k].get<uint64_t>() > uint64_t(hi)) throw bad(k);
    int64_t v = j[k].get<int64_t>();
    if (v < lo || v > hi) throw bad(k);
    return v;
  };
  auto number = [&](const char* k) -> double {
    if (!j.contains(k) || !j[k].is_number()) throw bad(k);
    return j[k].get<double>();
  };
  Record r;
  r.id = str("id");
  r.text = str("text");
  r.k = integer("k", 0, int64_t(1) << 40);
  if (!parse_seed(str("seed"), r.seed)) throw bad("seed");
  r.frames = integer("frames", 1, 1 << 20);
  r.sampling.sampler = str("sampler");
  r.sampling.steps = integer("steps", 1, 1 << 20);
  r.sampling.cfg = number("cfg");
  r.sampling.precision = str("precision");
  r.seconds = number("seconds");
  if (!j.contains("files") || !j["files"].is_array() || j["files"].empty() ||
      j["files"].size() > 16)
    throw bad("files");
  for (const json& f : j["files"]) {
    if (!f.is_object() || !f.contains("path") || !f["path"].is_string() || !f.contains("sha256") ||
        !f["sha256"].is_string())
      throw bad("files");
    OutFile o{f["path"].get<std::string>(), f["sha256"].get<std::string>()};
    if (!is_hex64(o.sha256)) throw bad("sha256");
    r.files.push_back(std::move(o));
  }
  return r;
}

Record expected_record(const Job& job, const Prompt& p, int64_t k) {
  Record r;
  r.id = p.id;
  r.text = p.text;
  r.k = k;
  r.seed = sample_seed(job.seed, p.id, k);
  r.frames = p.frames;
  r.sampling = job.sampling;
  for (const std::string& f : job.formats)
    for (const std::string& n : output_names(k, f)) r.files.push_back({p.id + "/" + n, ""});
  return r;
}

bool same_sample(const Record& a, const Record& b) {
  if (a.id != b.id || a.text != b.text || a.k != b.k || a.seed != b.seed || a.frames != b.frames ||
      !sampling_difference(a.sampling, b.sampling).empty() || a.files.size() != b.files.size())
    return false;
  for (size_t i = 0; i < a.files.size(); ++i)
    if (a.files[i].path != b.files[i].path) return false;
  return true;
}

ManifestText parse_manifest(std::string_view text, const std::string& name) {
  ManifestText m;
  size_t pos = 0;
  int64_t line = 0;
  while (pos < text.size()) {
    size_t end = text.find('\n', pos);
    ++line;
    if (end == std::string_view::npos) {  // cut off mid-append
      m.torn = true;
      break;
    }
    std::string_view l = text.substr(pos, end - pos);
    if (int64_t(l.size()) > kMaxManifestLineBytes)
      throw Error(name + " line " + std::to_string(line) + ": longer than " +
                  std::to_string(kMaxManifestLineBytes) + " bytes");
    m.records.push_back(parse_record(l, name + " line " + std::to_string(line)));
    m.line_of.push_back(line);
    pos = end + 1;
    m.good_bytes = int64_t(pos);
  }
  return m;
}

ManifestText read_manifest(const std::string& path) {
  bool exists = false;
  std::string text = read_bounded(path, kMaxManifestBytes, exists);
  return parse_manifest(text, path);
}

ManifestWriter::ManifestWriter(const std::string& path) : path_(path) {
  struct stat st;
  const bool existed = ::stat(path.c_str(), &st) == 0;
  fd_ = ::open(path.c_str(), O_WRONLY | O_CREAT | O_APPEND | O_CLOEXEC, 0644);
  if (fd_ < 0) throw Error(path + ": cannot open for appending (" + sys_error() + ")");
  if (::flock(fd_, LOCK_EX | LOCK_NB) != 0) {
    const bool busy = errno == EWOULDBLOCK;
    ::close(fd_);
    fd_ = -1;
    if (busy)
      throw Error(
          path + ": another process is running this shard on this folder (the manifest is locked)");
    throw Error(path + ": cannot lock (" + sys_error() + ")");
  }
  if (!existed) fsync_path(folder_of(path));
}

ManifestWriter::~ManifestWriter() {
  if (fd_ >= 0) ::close(fd_);  // closing releases the lock
}

void ManifestWriter::truncate(int64_t bytes) {
  if (::ftruncate(fd_, off_t(bytes)) != 0 || ::fsync(fd_) != 0)
    throw Error(path_ + ": cannot truncate (" + sys_error() + ")");
}

void ManifestWriter::rewrite(const std::vector<std::string>& lines) {
  // In place (the lock is on this file): a crash in between leaves a prefix of the lines,
  // possibly with a torn last one, which the next run handles like any other cut-off append.
  truncate(0);
  std::string all;
  for (const std::string& l : lines) all += l + "\n";
  if (!write_all(fd_, all.data(), all.size()) || ::fsync(fd_) != 0)
    throw Error(path_ + ": write failed (" + sys_error() + ")");
}

void ManifestWriter::append(const std::string& line) {
  struct stat st;
  if (::fstat(fd_, &st) != 0) throw Error(path_ + ": cannot stat (" + sys_error() + ")");
  const std::string l = line + "\n";
  if (!write_all(fd_, l.data(), l.size()) || ::fsync(fd_) != 0) {
    const std::string why = sys_error();
    if (::ftruncate(fd_, st.st_size) == 0) ::fsync(fd_);  // no partial line stays behind
    throw Error(path_ + ": append failed (" + why + ")");
  }
}

void fsync_path(const std::string& path) {
  int fd = ::open(path.c_str(), O_RDONLY | O_CLOEXEC);
  if (fd < 0) throw Error(path + ": cannot open to sync (" + sys_error() + ")");
  // Folders on some file systems refuse fsync (EINVAL): their entries are then as durable as
  // that file system makes them.
  const bool ok = ::fsync(fd) == 0 || errno == EINVAL;
  const std::string why = sys_error();
  ::close(fd);
  if (!ok) throw Error(path + ": fsync failed (" + why + ")");
}

bool file_matches(const std::string& path, const std::string& sha256) {
  try {
    return sha256_file(path) == sha256;
  } catch (const Error&) {
    return false;
  }
}

int64_t remove_temporaries(const std::string& dir, const std::vector<int64_t>& ks) {
  std::unique_ptr<DIR, int (*)(DIR*)> d(::opendir(dir.c_str()), &::closedir);
  if (!d) return 0;
  std::vector<std::string> doomed;
  while (const dirent* e = ::readdir(d.get())) {
    const std::string n = e->d_name;
    if (n.find(".tmp") == std::string::npos) continue;
    for (int64_t k : ks) {
      const std::string head = std::to_string(k) + ".";
      if (n.compare(0, head.size(), head) == 0) {
        doomed.push_back(n);
        break;
      }
    }
  }
  int64_t removed = 0;
  for (const std::string& n : doomed) removed += std::remove((dir + "/" + n).c_str()) == 0;
  return removed;
}

// Removes the files of folder `dir` whose names start with `prefix` (leftovers of a crash).
static void remove_prefixed(const std::string& dir, const std::string& prefix) {
  std::unique_ptr<DIR, int (*)(DIR*)> d(::opendir(dir.c_str()), &::closedir);
  if (!d) return;
  std::vector<std::string> doomed;
  while (const dirent* e = ::readdir(d.get()))
    if (std::strncmp(e->d_name, prefix.c_str(), prefix.size()) == 0) doomed.push_back(e->d_name);
  for (const std::string& n : doomed) std::remove((dir + "/" + n).c_str());
}

std::string create_or_read_job(const std::string& path, const std::string& text,
                               const std::string& tmp_tag) {
  bool exists = false;
  std::string old = read_bounded(path, 4 * (64ll << 20), exists);
  const std::string tmp_head = path + ".tmp." + tmp_tag + ".";
  remove_prefixed(folder_of(path), fs::path(tmp_head).filename().string());
  if (exists) return old;
  const std::string tmp = tmp_head + std::to_string(::getpid());
  int fd = ::open(tmp.c_str(), O_WRONLY | O_CREAT | O_TRUNC | O_CLOEXEC, 0644);
  if (fd < 0) throw Error(tmp + ": cannot create (" + sys_error() + ")");
  const bool ok = write_all(fd, text.data(), text.size()) && ::fsync(fd) == 0;
  ::close(fd);
  if (!ok) {
    std::remove(tmp.c_str());
    throw Error(path + ": write failed");
  }
  const bool linked = ::link(tmp.c_str(), path.c_str()) == 0;
  const int link_errno = errno;
  std::remove(tmp.c_str());
  if (linked) {
    fsync_path(folder_of(path));
    return text;
  }
  if (link_errno != EEXIST)
    throw Error(path + ": cannot create (" + std::strerror(link_errno) + ")");
  old = read_bounded(path, 4 * (64ll << 20), exists);  // another shard was first
  return old;
}

void write_text_durable(const std::string& path, const std::string& text) {
  remove_prefixed(folder_of(path), fs::path(path).filename().string() + ".tmp.");
  write_file_atomic(path, text.data(), text.size());
  fsync_path(path);
  fsync_path(folder_of(path));
}

}  // namespace tmo::cli::batch
