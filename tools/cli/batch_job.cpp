#include "tools/cli/batch_job.h"
#include "tools/cli/usage_error.h"

#include <sys/stat.h>

#include <cerrno>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <map>
#include <memory>
#include <nlohmann/json.hpp>

#include "kernels/error.h"
#include "models/sizes.h"

namespace tmo::cli::batch {

using nlohmann::json;

namespace {

// A value shown in an error: JSON-quoted, so control characters stay on one line.
std::string show(const std::string& s) {
  return json(s).dump(-1, ' ', false, json::error_handler_t::replace);
}

std::string ascii_lower(std::string s) {
  for (char& c : s)
    if (c >= 'A' && c <= 'Z') c = char(c - 'A' + 'a');
  return s;
}

bool ends_with(const std::string& s, const char* tail) {
  const size_t n = std::strlen(tail);
  return s.size() >= n && s.compare(s.size() - n, n, tail) == 0;
}

bool blank(std::string_view s) {
  for (char c : s)
    if (c != ' ' && c != '\t' && c != '\r') return false;
  return true;
}

// An integer field in [lo, hi]; `what` names it in errors.
int64_t int_field(const json& v, const std::string& where, const char* what, int64_t lo,
                  int64_t hi) {
  if (!v.is_number_integer())
    throw Error(where + ": \"" + what + "\" must be an integer, not " + v.dump());
  const bool big = v.is_number_unsigned() && v.get<uint64_t>() > uint64_t(hi);
  if (big || v.get<int64_t>() < lo || v.get<int64_t>() > hi)
    throw Error(where + ": \"" + what + "\" " + v.dump() + " is out of range (" +
                std::to_string(lo) + " to " + std::to_string(hi) + ")");
  return v.get<int64_t>();
}

// One-line form of nlohmann's parse error ("[json.exception.parse_error.101] parse error at
// line 1, column 5: syntax error ..." -> "column 5: syntax error ...").
std::string json_problem(const json::parse_error& e) {
  std::string m = e.what();
  size_t p = m.find("column ");
  if (p != std::string::npos) m = m.substr(p);
  for (char& c : m)
    if (c == '\n' || c == '\r') c = ' ';
  return m;
}

}  // namespace

std::string id_problem(const std::string& id) {
  if (id.empty()) return "it is empty";
  if (int64_t(id.size()) > kMaxIdBytes)
    return "it is longer than " + std::to_string(kMaxIdBytes) + " bytes";
  for (unsigned char c : id) {
    if (c == '/' || c == '\\') return "it contains a path separator";
    if (c < 0x20 || c == 0x7f) return "it contains a control character";
  }
  if (id[0] == '.') return "it starts with '.'";
  if (id.front() == ' ' || id.back() == ' ') return "it starts or ends with a space";
  if (ends_with(id, ".json") || ends_with(id, ".jsonl"))
    return "it ends in .json or .jsonl (the names of the job's own files)";
  if (id.find(".tmp") != std::string::npos) return "it contains \".tmp\" (temporary files)";
  return "";
}

std::vector<Prompt> parse_prompts(std::string_view text, const std::string& name,
                                  const PromptDefaults& d) {
  if (int64_t(text.size()) > kMaxFileBytes)
    throw Error(name + ": larger than " + std::to_string(kMaxFileBytes >> 20) + " MiB");
  if (text.substr(0, 3) == "\xEF\xBB\xBF") text.remove_prefix(3);
  std::vector<Prompt> out;
  std::map<std::string, int64_t> seen;  // lower-case id -> line
  int64_t line = 0, items = 0;
  size_t pos = 0;
  while (pos < text.size()) {
    size_t end = text.find('\n', pos);
    if (end == std::string_view::npos) end = text.size();
    std::string_view l = text.substr(pos, end - pos);
    pos = end + 1;
    if (++line > kMaxLines)
      throw Error(name + ": more than " + std::to_string(kMaxLines) + " lines");
    const std::string where = name + " line " + std::to_string(line);
    if (int64_t(l.size()) > kMaxLineBytes)
      throw Error(where + ": longer than " + std::to_string(kMaxLineBytes) + " bytes");
    if (blank(l)) continue;
    json j;
    try {
      j = json::parse(l);
    } catch (const json::parse_error& e) {
      throw Error(where + ": not valid JSON (" + json_problem(e) + ")");
    }
    if (!j.is_object())
      throw Error(where + ": expected a JSON object {\"id\": ..., \"text\": ...}, got " +
                  std::string(j.type_name()));
    for (auto it = j.begin(); it != j.end(); ++it)
      if (it.key() != "id" && it.key() != "text" && it.key() != "frames" && it.key() != "samples")
        throw Error(where + ": unknown key " + show(it.key()) +
                    " (the keys are id, text, frames, samples)");
    Prompt p;
    p.line = line;
    if (!j.contains("id") || !j["id"].is_string())
      throw Error(where + ": \"id\" (a string) is missing");
    p.id = j["id"].get<std::string>();
    if (std::string why = id_problem(p.id); !why.empty())
      throw Error(where + ": id " + show(p.id) + " is not a safe folder name (" + why + ")");
    if (!j.contains("text") || !j["text"].is_string())
      throw Error(where + ": \"text\" (a string) is missing");
    p.text = j["text"].get<std::string>();
    if (p.text.find_first_not_of(" \t\r\n\f\v") == std::string::npos)
      throw Error(where + ": the text is empty");
    if (p.text.find('\0') != std::string::npos) throw Error(where + ": the text contains NUL");
    if (int64_t(p.text.size()) > kMaxTextBytes)
      throw Error(where + ": the text is longer than " + std::to_string(kMaxTextBytes) + " bytes");
    p.frames =
        j.contains("frames") ? int_field(j["frames"], where, "frames", 1, kMaxFrames) : d.frames;
    if (d.frames_override > 0) p.frames = d.frames_override;
    p.samples = j.contains("samples")
                    ? int_field(j["samples"], where, "samples", 1, kMaxSamplesPerPrompt)
                    : 1;
    if (d.samples_override > 0) p.samples = d.samples_override;
    const std::string key = ascii_lower(p.id);
    if (auto it = seen.find(key); it != seen.end()) {
      const Prompt& q = out[size_t(it->second)];
      if (q.id == p.id)
        throw Error(where + ": duplicate id " + show(p.id) + " (first on line " +
                    std::to_string(q.line) + ")");
      throw Error(where + ": id " + show(p.id) + " differs only in letter case from " + show(q.id) +
                  " on line " + std::to_string(q.line) +
                  " (they would share a folder on case-insensitive file systems)");
    }
    seen[key] = int64_t(out.size());
    items += p.samples;
    if (items > kMaxItems)
      throw Error(where + ": the job exceeds " + std::to_string(kMaxItems) + " samples");
    out.push_back(std::move(p));
  }
  if (out.empty()) throw Error(name + ": no prompts (one JSON object per line)");
  return out;
}

std::vector<Prompt> read_prompts(const std::string& path, const PromptDefaults& d) {
  struct stat st;
  if (::stat(path.c_str(), &st) != 0)
    throw Error(path + ": cannot open (" + std::strerror(errno) + ")");
  if (!S_ISREG(st.st_mode)) throw Error(path + ": not a regular file");
  if (st.st_size > kMaxFileBytes)
    throw Error(path + ": larger than " + std::to_string(kMaxFileBytes >> 20) + " MiB");
  std::unique_ptr<FILE, int (*)(FILE*)> f(std::fopen(path.c_str(), "rb"), &std::fclose);
  if (!f) throw Error(path + ": cannot open (" + std::strerror(errno) + ")");
  std::string text(size_t(st.st_size) + 1, '\0');
  size_t got = std::fread(text.data(), 1, text.size(), f.get());
  if (std::ferror(f.get())) throw Error(path + ": read failed");
  if (int64_t(got) > kMaxFileBytes)
    throw Error(path + ": larger than " + std::to_string(kMaxFileBytes >> 20) + " MiB");
  text.resize(got);
  return parse_prompts(text, path, d);
}

uint64_t fnv1a64(std::string_view s) {
  uint64_t h = 0xcbf29ce484222325ull;
  for (unsigned char c : s) {
    h ^= c;
    h *= 0x100000001b3ull;
  }
  return h;
}

uint64_t mix64(uint64_t z) {
  z += 0x9e3779b97f4a7c15ull;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
  return z ^ (z >> 31);
}

uint64_t sample_seed(uint64_t seed, const std::string& id, int64_t k) {
  return mix64(mix64(mix64(seed) ^ fnv1a64(id)) ^ uint64_t(k));
}

std::string Shard::name() const { return std::to_string(i) + "-of-" + std::to_string(n); }

namespace {

bool parse_count(const std::string& s, int64_t& v) {
  if (s.empty() || s.size() > 9) return false;
  v = 0;
  for (char c : s) {
    if (c < '0' || c > '9') return false;
    v = v * 10 + (c - '0');
  }
  return true;
}

}  // namespace

Shard parse_shard(const std::string& s) {
  const size_t slash = s.find('/');
  Shard r;
  r.from = "--shard";
  if (slash == std::string::npos || !parse_count(s.substr(0, slash), r.i) ||
      !parse_count(s.substr(slash + 1), r.n))
    throw UsageError("--shard must be i/n (e.g. 0/4), not '" + s + "'");
  if (r.n < 1 || r.n > 100000 || r.i >= r.n)
    throw UsageError("--shard " + s + ": need 0 <= i < n <= 100000");
  return r;
}

bool shard_from_env(const std::function<const char*(const char*)>& env, Shard& out) {
  const char* id = env("SLURM_ARRAY_TASK_ID");
  if (!id) return false;
  const char* mn = env("SLURM_ARRAY_TASK_MIN");
  const char* cnt = env("SLURM_ARRAY_TASK_COUNT");
  int64_t i = 0, m = 0, n = 0;
  if (!mn || !cnt)
    throw Error(
        "SLURM_ARRAY_TASK_ID is set but SLURM_ARRAY_TASK_MIN or _COUNT is not: pass --shard i/n");
  if (!parse_count(id, i) || !parse_count(mn, m) || !parse_count(cnt, n) || n < 1)
    throw Error(std::string("SLURM_ARRAY_TASK_ID/_MIN/_COUNT (") + id + ", " + mn + ", " + cnt +
                ") are not counts: pass --shard i/n");
  if (i < m || i - m >= n)
    throw Error(std::string("SLURM_ARRAY_TASK_ID ") + id + " with _MIN " + mn + " and _COUNT " +
                cnt +
                " is not an array 'MIN-MAX' with step 1 (a list, a step, or a resubmitted part "
                "of an array?): pass --shard i/n");
  out.i = i - m;
  out.n = n;
  out.from = "SLURM_ARRAY_TASK_*";
  return true;
}

int64_t total_items(const std::vector<Prompt>& prompts) {
  int64_t n = 0;
  for (const Prompt& p : prompts) n += p.samples;
  return n;
}

std::vector<Item> shard_items(const std::vector<Prompt>& prompts, const Shard& s) {
  std::vector<Item> out;
  int64_t j = 0;
  for (size_t p = 0; p < prompts.size(); ++p)
    for (int64_t k = 0; k < prompts[p].samples; ++k, ++j)
      if (j % s.n == s.i) out.push_back({int64_t(p), k, j});
  return out;
}

const std::vector<std::string>& output_formats() {
  static const std::vector<std::string> f = {"npy", "joints", "bvh", "smpl"};
  return f;
}

std::vector<std::string> output_names(int64_t k, const std::string& format) {
  const std::string s = std::to_string(k);
  if (format == "npy") return {s + ".npy"};
  if (format == "joints") return {s + ".joints.npy"};
  if (format == "bvh") return {s + ".p1.bvh", s + ".p2.bvh"};
  if (format == "smpl") return {s + ".p1.npz", s + ".p2.npz"};
  throw Error("unknown output format '" + format + "'");
}

void put_sampling(nlohmann::ordered_json& o, const Sampling& s) {
  o["sampler"] = s.sampler;
  o["steps"] = s.steps;
  o["cfg"] = s.cfg;
  o["precision"] = s.precision;
}

bool parse_seed(const std::string& s, uint64_t& seed) {
  if (s.empty() || s.size() > 20 || s.find_first_not_of("0123456789") != std::string::npos)
    return false;
  errno = 0;
  seed = std::strtoull(s.c_str(), nullptr, 10);
  return errno != ERANGE;
}

namespace {
std::string made_with(const std::string& what, const std::string& x, const std::string& y) {
  return "it was made with " + what + " " + x + " and this run has " + y;
}
}  // namespace

std::string sampling_difference(const Sampling& a, const Sampling& b) {
  const auto diff = made_with;
  if (a.sampler != b.sampler) return diff("--sampler", a.sampler, b.sampler);
  if (a.steps != b.steps) return diff("--steps", std::to_string(a.steps), std::to_string(b.steps));
  if (json(a.cfg) != json(b.cfg)) return diff("--cfg", json(a.cfg).dump(), json(b.cfg).dump());
  if (a.precision != b.precision) return diff("--precision", a.precision, b.precision);
  return "";
}

std::string job_json(const Job& j) {
  nlohmann::ordered_json o;
  o["format"] = "timotion-batch-job";
  o["version"] = 1;
  o["shards"] = j.shards;
  o["seed"] = std::to_string(j.seed);
  put_sampling(o, j.sampling);
  o["formats"] = j.formats;
  o["foot_lock"] = j.foot_lock;
  o["template_lengths"] = j.template_lengths;
  o["model"] = j.model;
  o["prompts"] = nlohmann::ordered_json::array();
  for (const Prompt& p : j.prompts) {
    nlohmann::ordered_json e;
    e["id"] = p.id;
    e["text"] = p.text;
    e["frames"] = p.frames;
    e["samples"] = p.samples;
    o["prompts"].push_back(e);
  }
  std::string s = o.dump(-1, ' ', false, json::error_handler_t::strict);
  return s + "\n";
}

Job parse_job(std::string_view text, const std::string& name) {
  json o;
  try {
    o = json::parse(text);
  } catch (const json::parse_error& e) {
    throw Error(name + ": not a batch job file (" + json_problem(e) + ")");
  }
  auto bad = [&](const std::string& what) {
    return Error(name + ": not a batch job file (" + what + ")");
  };
  if (!o.is_object() || o.value("format", "") != "timotion-batch-job") throw bad("format");
  if (!o.contains("version") || o["version"] != 1) throw bad("version");
  Job j;
  auto str = [&](const char* k) {
    if (!o.contains(k) || !o[k].is_string()) throw bad(k);
    return o[k].get<std::string>();
  };
  auto integer = [&](const json& v, const char* k, int64_t lo, int64_t hi) {
    if (!v.is_number_integer()) throw bad(k);
    if (v.is_number_unsigned() && v.get<uint64_t>() > uint64_t(hi)) throw bad(k);
    const int64_t x = v.get<int64_t>();
    if (x < lo || x > hi) throw bad(k);
    return x;
  };
  if (!o.contains("shards") || !o.contains("steps") || !o.contains("cfg") ||
      !o["cfg"].is_number() || !o.contains("formats") || !o["formats"].is_array() ||
      !o.contains("prompts") || !o["prompts"].is_array())
    throw bad("fields");
  j.shards = integer(o["shards"], "shards", 1, 100000);
  if (!parse_seed(str("seed"), j.seed)) throw bad("seed");
  j.sampling.sampler = str("sampler");
  j.sampling.steps = integer(o["steps"], "steps", 1, tmo::kTrainSteps);
  j.sampling.cfg = o["cfg"].get<double>();
  j.sampling.precision = str("precision");
  j.model = str("model");
  const std::vector<std::string>& known = output_formats();
  size_t next = 0;  // the canonical order, each at most once
  for (const json& f : o["formats"]) {
    if (!f.is_string()) throw bad("formats");
    size_t i = next;
    while (i < known.size() && known[i] != f.get<std::string>()) ++i;
    if (i == known.size()) throw bad("formats");
    j.formats.push_back(known[i]);
    next = i + 1;
  }
  if (j.formats.empty()) throw bad("formats");
  for (const char* k : {"foot_lock", "template_lengths"})
    if (o.contains(k) && !o[k].is_boolean()) throw bad(k);
  j.foot_lock = o.value("foot_lock", false);
  j.template_lengths = o.value("template_lengths", false);
  int64_t items = 0;
  for (const json& p : o["prompts"]) {
    if (!p.is_object() || !p.contains("id") || !p["id"].is_string() || !p.contains("text") ||
        !p["text"].is_string() || !p.contains("frames") || !p.contains("samples"))
      throw bad("prompts");
    Prompt q;
    q.id = p["id"].get<std::string>();
    if (!id_problem(q.id).empty()) throw bad("id " + show(q.id));
    q.text = p["text"].get<std::string>();
    q.frames = integer(p["frames"], "frames", 1, kMaxFrames);
    q.samples = integer(p["samples"], "samples", 1, kMaxSamplesPerPrompt);
    q.line = int64_t(j.prompts.size()) + 1;
    items += q.samples;
    if (items > kMaxItems) throw bad("too many samples");
    j.prompts.push_back(std::move(q));
  }
  if (j.prompts.empty()) throw bad("no prompts");
  return j;
}

std::string job_difference(const Job& a, const Job& b) {
  if (a.shards != b.shards)
    return "it was started as " + std::to_string(a.shards) + " shards and this run is one of " +
           std::to_string(b.shards) + " (a resubmitted part of a Slurm array? pass --shard i/" +
           std::to_string(a.shards) + ")";
  const auto diff = made_with;
  if (a.seed != b.seed) return diff("--seed", std::to_string(a.seed), std::to_string(b.seed));
  if (std::string d = sampling_difference(a.sampling, b.sampling); !d.empty()) return d;
  auto list = [](const std::vector<std::string>& v) {
    std::string s;
    for (const std::string& f : v) s += (s.empty() ? "" : ",") + f;
    return s;
  };
  if (a.formats != b.formats) return diff("--formats", list(a.formats), list(b.formats));
  auto on = [](bool v) { return std::string(v ? "on" : "off"); };
  if (a.foot_lock != b.foot_lock) return diff("--foot-lock", on(a.foot_lock), on(b.foot_lock));
  if (a.template_lengths != b.template_lengths)
    return diff("--template-lengths", on(a.template_lengths), on(b.template_lengths));
  if (a.model != b.model) return "it was made with another model (" + a.model + ")";
  if (a.prompts.size() != b.prompts.size())
    return "it holds " + std::to_string(a.prompts.size()) + " prompts and this run has " +
           std::to_string(b.prompts.size());
  for (size_t i = 0; i < a.prompts.size(); ++i) {
    const Prompt &p = a.prompts[i], &q = b.prompts[i];
    if (p.id != q.id || p.text != q.text || p.frames != q.frames || p.samples != q.samples)
      return "prompt " + std::to_string(i + 1) + " differs (id " + show(p.id) + " there, " +
             show(q.id) + " here; or its text, frames or samples)";
  }
  return "";
}

}  // namespace tmo::cli::batch
