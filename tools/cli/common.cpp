#include "tools/cli/common.h"

#include <omp.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <map>

#include "kernels/error.h"
#include "models/synthetic.h"

namespace tmo::cli {

namespace fs = std::filesystem;

static double now_s() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

std::shared_ptr<const ModelFile> load_preset(const std::string& preset, uint64_t seed) {
  std::vector<uint8_t> bytes = make_synthetic(preset, seed);
  auto m = ModelFile::from_memory(std::move(bytes), "preset:" + preset);
  std::fprintf(stderr, "%s\n", synthetic_notice(*m).c_str());
  return m;
}

std::shared_ptr<const ModelFile> open_model(const std::string& path) {
  char magic[6] = {};
  if (FILE* f = std::fopen(path.c_str(), "rb")) {
    size_t got = std::fread(magic, 1, sizeof magic, f);
    std::fclose(f);
    if (got == 6 && std::memcmp(magic, "\x93NUMPY", 6) == 0)
      throw Error(path + ": is a .npy array, not a model file (.safetensors)");
  }
  try {
    return ModelFile::open(path);
  } catch (const Error& e) {
    // A readable file whose contents do not parse: say so first, then why.
    const std::string msg = e.what(), head = path + ": ";
    std::error_code ec;
    if (!fs::is_regular_file(path, ec) || msg.rfind(head, 0) != 0 ||
        msg.find("not a ") != std::string::npos || msg.find("cannot ") != std::string::npos)
      throw;
    throw Error(head + "not a timotion model file (" + msg.substr(head.size()) + ")");
  }
}

std::shared_ptr<const ModelFile> load_model(const std::string& path) {
  if (path.empty()) {
    std::fprintf(stderr,
                 "note: no --model given: using the embedded default, a synthetic 'transformer' "
                 "model made now (seed 0)\n");
    return load_preset("transformer", 0);
  }
  auto m = open_model(path);
  std::string note = synthetic_notice(*m);
  if (!note.empty()) std::fprintf(stderr, "%s\n", note.c_str());
  return m;
}

void set_threads(int n) {
  if (n < 0) throw Error("--threads must be 1 or more (0: all cores)");
  if (n > 0) omp_set_num_threads(n);
}

g::CompileOptions compile_options(const std::string& precision, bool profile,
                                  const std::string& matmul) {
  g::CompileOptions o;
  o.profile = profile;
  if (matmul == "onednn")
    o.onednn_matmul = true;
  else if (matmul != "native")
    throw Error("--matmul must be native or onednn, not '" + matmul + "'");
  if (precision == "fp32" || precision == "f32")
    o.wtype = k::WType::f32;
  else if (precision == "bf16")
    o.wtype = k::WType::bf16;
  else
    throw Error("--precision must be fp32 or bf16, not '" + precision + "'");
  return o;
}

NpyArray read_f32(const std::string& path, const std::vector<int64_t>& want,
                  const std::string& what) {
  NpyArray a = read_npy(path);
  if (a.is_int) throw Error(what + " " + path + ": expected float32 values, got integers");
  bool ok = a.shape.size() == want.size();
  for (size_t i = 0; ok && i < want.size(); ++i) ok = want[i] < 0 || want[i] == a.shape[i];
  if (!ok) {
    std::string w = "(";
    for (size_t i = 0; i < want.size(); ++i)
      w += (i ? ", " : "") + (want[i] < 0 ? std::string("*") : std::to_string(want[i]));
    throw Error(what + " " + path + ": shape " + a.shape_str() + ", expected " + w + ")");
  }
  for (int64_t d : a.shape)
    if (d == 0) throw Error(what + " " + path + ": empty array " + a.shape_str());
  return a;
}

void require_finite(const NpyArray& a, const std::string& what) {
  for (size_t i = 0; i < a.f32.size(); ++i)
    if (!std::isfinite(a.f32[i]))
      throw Error(what + ": value " + std::to_string(i) + " is not finite (" +
                  std::to_string(a.f32[i]) + ")");
}

void check_writable(const std::string& path, const std::string& what) {
  if (path.empty()) return;
  fs::path p(path);
  fs::path dir = p.has_parent_path() ? p.parent_path() : fs::path(".");
  std::error_code ec;
  if (!fs::is_directory(dir, ec))
    throw Error(what + " " + path + ": folder " + dir.string() + " does not exist");
  if (::access(dir.c_str(), W_OK) != 0)
    throw Error(what + " " + path + ": folder " + dir.string() + " is not writable");
  if (fs::is_directory(p, ec)) throw Error(what + " " + path + " is a folder, not a file");
}

Progress::Progress(std::string label)
    : label_(std::move(label)), tty_(::isatty(2)), start_(now_s()) {}

bool Progress::operator()(int done, int total) {
  if (!tty_) return true;
  const int width = 30;
  int fill = total ? done * width / total : width;
  double el = now_s() - start_;
  double eta = done ? el / done * (total - done) : 0;
  std::fprintf(stderr, "\r%s [%.*s%*s] %d/%d  %.1fs elapsed, %.1fs left ", label_.c_str(), fill,
               "##############################", width - fill, "", done, total, el, eta);
  std::fflush(stderr);
  drawn_ = true;
  return true;
}

Progress::~Progress() {
  if (drawn_) std::fprintf(stderr, "\n");
}

// Time per op kind; ops of the embedding program (the second) are listed as "op (embedding)".
void print_profile(std::initializer_list<const g::Program*> progs, double total_seconds, int runs) {
  struct Row {
    double s = 0, flops = 0;
    int64_t calls = 0;
  };
  std::map<std::string, Row> by_op;
  double sum = 0;
  int pi = 0;
  for (const g::Program* p : progs) {
    for (const auto& st : p->stats()) {
      if (!st.calls) continue;
      Row& r = by_op[std::string(g::op_name(st.op)) + (pi ? " (embedding)" : "")];
      r.s += st.seconds;
      r.calls += st.calls;
      r.flops += st.flops * double(st.calls);
      sum += st.seconds;
    }
    ++pi;
  }
  std::vector<std::pair<std::string, Row>> rows(by_op.begin(), by_op.end());
  std::sort(rows.begin(), rows.end(), [](auto& a, auto& b) { return a.second.s > b.second.s; });
  std::fprintf(stderr, "\nprofile: %d network runs, %.3f s in nodes of %.3f s total\n", runs, sum,
               total_seconds);
  std::fprintf(stderr, "%-22s %8s %10s %10s %10s\n", "op", "share", "seconds", "calls", "GFLOP/s");
  for (auto& [name, r] : rows)
    std::fprintf(stderr, "%-22s %7.1f%% %10.3f %10lld %10.1f\n", name.c_str(),
                 sum > 0 ? 100 * r.s / sum : 0.0, r.s, (long long)r.calls,
                 r.s > 0 ? r.flops / r.s * 1e-9 : 0.0);
}

}  // namespace tmo::cli
