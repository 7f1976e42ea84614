// timotion batch: many samples from a JSONL prompts file into a folder, resumable and sharded
// (one shard per Slurm array task), and `batch --merge D` to check and merge the shards.
#include <fcntl.h>
#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <cstring>
#include <filesystem>
#include <map>
#include <nlohmann/json.hpp>
#include <regex>
#include <set>

#include "diffusion/limits.h"
#include "diffusion/schedule.h"
#include "diffusion/solvers.h"
#include "graph/npy.h"
#include "models/export_bvh.h"
#include "models/export_smpl.h"
#include "models/motion.h"
#include "models/sizes.h"
#include "kernels/error.h"
#include "tools/cli/batch_gen.h"
#include "tools/cli/batch_job.h"
#include "tools/cli/batch_manifest.h"
#include "tools/cli/commands.h"
#include "tools/cli/common.h"
#include "tools/cli/sha256.h"

namespace tmo::cli {

namespace {

namespace fs = std::filesystem;
using namespace batch;

struct BatchArgs {
  std::string model, prompts, out_dir, merge, sampler = "ddim", precision = "fp32", formats = "npy",
                                              shard;
  int64_t samples = 0, frames = 0, batch = 1;
  int steps = 0, threads = 0;
  double cfg = -1;
  uint64_t seed = 0;
  bool json_progress = false, foot_lock = false, template_lengths = false;
  CLI::Option *cfg_opt = nullptr, *steps_opt = nullptr, *samples_opt = nullptr,
              *frames_opt = nullptr;
};

double now() {
  return std::chrono::duration<double>(std::chrono::steady_clock::now().time_since_epoch()).count();
}

// "npy,joints" -> the formats in their canonical order (output_formats()); refuses unknown ones.
std::vector<std::string> parse_formats(const std::string& s) {
  std::set<std::string> want;
  size_t pos = 0;
  while (pos <= s.size()) {
    size_t end = s.find(',', pos);
    if (end == std::string::npos) end = s.size();
    std::string f = s.substr(pos, end - pos);
    pos = end + 1;
    const auto& known = output_formats();
    if (std::find(known.begin(), known.end(), f) == known.end())
      throw UsageError("--formats: unknown format '" + f + "' (formats: npy, joints, bvh, smpl)");
    want.insert(f);
  }
  std::vector<std::string> out;
  for (const std::string& f : output_formats())
    if (want.count(f)) out.push_back(f);
  return out;
}

// The folder exists (made if needed) and a file can be created in it.
void prepare_out_dir(const std::string& d) {
  std::error_code ec;
  if (fs::exists(d, ec) && !fs::is_directory(d, ec))
    throw Error("--out-dir " + d + " is not a folder");
  fs::create_directories(d, ec);
  if (ec) throw Error("--out-dir " + d + ": cannot create (" + ec.message() + ")");
  const std::string probe = d + "/.timotion-write-probe." + std::to_string(::getpid());
  int fd = ::open(probe.c_str(), O_WRONLY | O_CREAT | O_EXCL | O_CLOEXEC, 0644);
  if (fd < 0) throw Error("--out-dir " + d + " is not writable (" + std::strerror(errno) + ")");
  ::close(fd);
  std::remove(probe.c_str());
}

std::string model_identity(const ModelFile& m) {
  const std::string cfg = config_to_json(m.config());
  return (m.config().source.empty() ? std::string("model") : m.config().source) + ", " +
         std::to_string(m.file_size()) + " bytes, config sha256 " +
         sha256_hex(cfg.data(), cfg.size()).substr(0, 16);
}

std::string hms(double s) {
  if (!(s >= 0) || s > 1e8) return "?";
  const int64_t t = int64_t(s + 0.5);
  char buf[32];
  std::snprintf(buf, sizeof buf, "%lld:%02lld:%02lld", (long long)(t / 3600),
                (long long)(t / 60 % 60), (long long)(t % 60));
  return buf;
}

// The bytes of every output file of a sample, in the order of want.files (all made in memory
// before any is written: an exporter's failure leaves no file).
std::vector<std::string> sample_files(const Job& job, const Record& want, const GenOutput& o) {
  const int64_t T = want.frames;
  std::vector<std::string> bytes;
  auto npy = [&](const std::vector<float>& v, const std::vector<int64_t>& shape) {
    std::vector<uint8_t> b = npy_bytes(v.data(), 4, "<f4", shape);
    bytes.emplace_back(b.begin(), b.end());
  };
  motion::AnimateOptions ao;
  ao.foot_lock = job.foot_lock;
  ao.template_lengths = job.template_lengths;
  std::vector<motion::Animation> anim;  // per person, made once for bvh and smpl
  for (const std::string& f : job.formats) {
    if (f == "npy") npy(o.motion, {T, 2, motion::kFeatures});
    if (f == "joints") npy(o.joints, {2, T, motion::kJoints, 3});
    if (f != "bvh" && f != "smpl") continue;
    if (anim.empty())
      for (int p = 0; p < 2; ++p) anim.push_back(motion::animate(o.motion.data(), T, p, ao));
    for (int p = 0; p < 2; ++p) {
      if (f == "bvh") bytes.push_back(motion::bvh_from_animation(anim[size_t(p)]));
      if (f == "smpl") {
        std::vector<uint8_t> z = motion::smpl_npz_from_animation(anim[size_t(p)]);
        bytes.emplace_back(z.begin(), z.end());
      }
    }
  }
  if (bytes.size() != want.files.size()) throw Error("batch: output files do not match formats");
  return bytes;
}

// Writes a sample's files (each atomically, then fsynced, then the folder) and returns them
// with the checksums of their bytes.
std::vector<OutFile> write_sample(const std::string& D, const Job& job, const Record& want,
                                  const GenOutput& o) {
  const std::vector<std::string> bytes = sample_files(job, want, o);
  std::vector<OutFile> files;
  for (size_t i = 0; i < bytes.size(); ++i) {
    const std::string path = D + "/" + want.files[i].path;
    write_file_atomic(path, bytes[i].data(), bytes[i].size());
    fsync_path(path);
    files.push_back({want.files[i].path, sha256_hex(bytes[i].data(), bytes[i].size())});
  }
  fsync_path(D + "/" + want.id);
  return files;
}

bool record_verifies(const std::string& D, const Record& r) {
  for (const OutFile& f : r.files)
    if (!file_matches(D + "/" + f.path, f.sha256)) return false;
  return true;
}

void run_batch(const BatchArgs& a) {
  // ---- everything checked before anything runs (the model is loaded last); a wrong option
  // is a usage error (exit 2)
  set_threads(a.threads);
  if (a.prompts.empty()) throw UsageError("give --prompts P.jsonl (or --merge D)");
  if (a.out_dir.empty()) throw UsageError("give --out-dir D");
  if (a.batch < 1 || a.batch > 64)
    throw UsageError("--batch must be 1 to 64, not " + std::to_string(a.batch));
  if (a.samples_opt->count() && (a.samples < 1 || a.samples > kMaxSamplesPerPrompt))
    throw UsageError("--samples-per-prompt must be 1 to " + std::to_string(kMaxSamplesPerPrompt));
  if (a.frames_opt->count() && (a.frames < 1 || a.frames > kMaxFrames))
    throw UsageError("--frames must be 1 to " + std::to_string(kMaxFrames) + ", not " +
                     std::to_string(a.frames));
  if (a.cfg_opt->count() && !(a.cfg >= 0 && a.cfg <= diff::kMaxCfg))
    throw UsageError("--cfg must be 0 to " + std::to_string(int(diff::kMaxCfg)) + ", not " +
                     std::to_string(a.cfg));
  // the sampler's name is checked when parsed (exit 2); its steps here, or below for the
  // model's default count
  if (a.steps_opt->count()) check_sampler_args(a.sampler, a.steps, nullptr, 0.0);
  const diff::SamplerKind kind = diff::parse_sampler(a.sampler);
  compile_options(a.precision, false);  // rejects an unknown precision
  const std::vector<std::string> formats = parse_formats(a.formats);
  Shard shard;
  if (!a.shard.empty())
    shard = parse_shard(a.shard);
  else
    shard_from_env([](const char* n) { return std::getenv(n); }, shard);
  PromptDefaults pd;
  pd.frames = -1;  // the model's, once it is loaded
  pd.frames_override = a.frames_opt->count() ? a.frames : 0;
  pd.samples_override = a.samples_opt->count() ? a.samples : 0;
  std::vector<Prompt> prompts = read_prompts(a.prompts, pd);
  const std::string D = a.out_dir;
  prepare_out_dir(D);

  auto m = load_model(a.model);
  const ModelConfig& c = m->config();
  Job job;
  job.prompts = std::move(prompts);
  for (Prompt& p : job.prompts)
    if (p.frames < 0) p.frames = c.default_frames;
  job.shards = shard.n;
  job.seed = a.seed;
  job.sampling.sampler = diff::sampler_name(kind);
  job.sampling.steps = a.steps_opt->count() ? a.steps : c.default_steps;
  check_sampler_args(job.sampling.sampler, int(job.sampling.steps), nullptr, 0.0);
  job.sampling.cfg = a.cfg_opt->count() ? a.cfg : c.default_cfg;
  job.sampling.precision = a.precision == "f32" ? "fp32" : a.precision;
  job.formats = formats;
  job.foot_lock = a.foot_lock;
  job.template_lengths = a.template_lengths;
  job.model = model_identity(*m);

  // ---- the folder's job: this run must be the same one
  const std::string job_path = D + "/job.json";
  const std::string have =
      create_or_read_job(job_path, job_json(job), "shard" + std::to_string(shard.i));
  if (std::string why = job_difference(parse_job(have, job_path), job); !why.empty())
    throw Error("--out-dir " + D + " holds another job: " + why +
                " (rerun with its settings, or use a fresh --out-dir)");

  // ---- what this shard has done already (its manifest, verified against the files)
  const std::vector<Item> items = shard_items(job.prompts, shard);
  std::map<std::pair<std::string, int64_t>, size_t> mine;  // (id, k) -> index into items
  for (size_t i = 0; i < items.size(); ++i)
    mine[{job.prompts[size_t(items[i].prompt)].id, items[i].k}] = i;
  ManifestWriter mw(D + "/manifest." + shard.name() + ".jsonl");
  ManifestText mt;
  try {
    mt = read_manifest(mw.path());
  } catch (const Error& e) {
    // Not what a cut-off run leaves (that is a torn last line): say how to go on.
    throw Error(std::string(e.what()) +
                " (delete that line and rerun: its sample is then verified or made again)");
  }
  std::vector<bool> done(items.size(), false);
  std::vector<std::string> kept;
  int64_t dropped = 0;
  for (const Record& r : mt.records) {
    auto it = mine.find({r.id, r.k});
    if (it == mine.end() || done[it->second]) {
      ++dropped;
      continue;
    }
    const Item& item = items[it->second];
    if (!same_sample(r, expected_record(job, job.prompts[size_t(item.prompt)], item.k)) ||
        !record_verifies(D, r)) {
      ++dropped;
      continue;
    }
    done[it->second] = true;
    kept.push_back(record_json(r));
  }
  if (dropped)
    mw.rewrite(kept);
  else if (mt.torn)
    mw.truncate(mt.good_bytes);
  // leftovers of a run killed while writing: this shard's temporary files only
  std::map<std::string, std::vector<int64_t>> ks_by_id;
  for (const Item& it : items) ks_by_id[job.prompts[size_t(it.prompt)].id].push_back(it.k);
  int64_t removed = 0;
  for (const auto& [id, ks] : ks_by_id) removed += remove_temporaries(D + "/" + id, ks);

  std::vector<size_t> todo;
  for (size_t i = 0; i < items.size(); ++i)
    if (!done[i]) todo.push_back(i);
  const int64_t total = int64_t(items.size()), before = total - int64_t(todo.size());
  std::fprintf(stderr,
               "batch: shard %s (%s): %lld of %lld samples, %lld done before%s%s; %s %lld steps, "
               "cfg %g, %s, network batch %lld\n",
               shard.name().c_str(), shard.from.c_str(), (long long)total,
               (long long)total_items(job.prompts), (long long)before,
               mt.torn ? ", a cut-off manifest line dropped" : "",
               dropped
                   ? (", " + std::to_string(dropped) + " unverified manifest lines dropped").c_str()
                   : "",
               job.sampling.sampler.c_str(), (long long)job.sampling.steps, job.sampling.cfg,
               job.sampling.precision.c_str(), (long long)a.batch);
  if (removed)
    std::fprintf(stderr, "batch: removed %lld temporary files of a cut-off run\n",
                 (long long)removed);
  if (todo.empty()) {
    std::fprintf(stderr, "batch: shard %s complete: %lld samples in %s\n", shard.name().c_str(),
                 (long long)total, D.c_str());
    return;
  }

  // ---- network batches: pending items by length (less padding), then job order
  std::stable_sort(todo.begin(), todo.end(), [&](size_t x, size_t y) {
    return job.prompts[size_t(items[x].prompt)].frames <
           job.prompts[size_t(items[y].prompt)].frames;
  });
  int64_t Tmax = 0;
  for (size_t i : todo) Tmax = std::max(Tmax, job.prompts[size_t(items[i].prompt)].frames);
  GenSettings gs;
  gs.sampler = job.sampling.sampler;
  gs.steps = int(job.sampling.steps);
  gs.cfg = job.sampling.cfg;
  gs.precision = job.sampling.precision;
  gs.joints = std::find(formats.begin(), formats.end(), "joints") != formats.end();
  const int64_t B = std::min<int64_t>(a.batch, int64_t(todo.size()));
  BatchGenerator gen(m, B, Tmax, gs);
  std::set<std::string> made_dirs;
  const double t0 = now();
  int64_t made = 0;
  for (size_t pos = 0; pos < todo.size();) {
    std::vector<size_t> group;
    const int64_t T0 = job.prompts[size_t(items[todo[pos]].prompt)].frames;
    while (pos < todo.size() && int64_t(group.size()) < B &&
           (gen.mixes_lengths() || job.prompts[size_t(items[todo[pos]].prompt)].frames == T0))
      group.push_back(todo[pos++]);
    std::vector<GenItem> gi;
    std::vector<Record> want;
    for (size_t i : group) {
      const Prompt& p = job.prompts[size_t(items[i].prompt)];
      want.push_back(expected_record(job, p, items[i].k));
      gi.push_back({p.text, p.frames, want.back().seed});
    }
    const double tb = now();
    std::vector<GenOutput> outs = gen.generate(gi);
    const double per = (now() - tb) / double(group.size());
    for (size_t g = 0; g < group.size(); ++g) {
      Record& r = want[g];
      const std::string dir = D + "/" + r.id;
      if (made_dirs.insert(dir).second) {
        std::error_code ec;
        fs::create_directories(dir, ec);
        if (ec) throw Error(dir + ": cannot create (" + ec.message() + ")");
        fsync_path(D);
      }
      r.files = write_sample(D, job, r, outs[g]);
      r.seconds = per;
      mw.append(record_json(r));
      ++made;
      const double el = now() - t0, rate = double(made) / el;
      const double eta = double(int64_t(todo.size()) - made) / rate;
      if (a.json_progress) {
        nlohmann::ordered_json j;
        j["event"] = "sample";
        j["shard"] = shard.name();
        j["id"] = r.id;
        j["k"] = r.k;
        j["done"] = before + made;
        j["total"] = total;
        j["seconds"] = double(int64_t(per * 1000 + 0.5)) / 1000;
        j["samples_per_min"] = double(int64_t(rate * 60 * 100 + 0.5)) / 100;
        j["eta_seconds"] = double(int64_t(eta * 10 + 0.5)) / 10;
        std::printf("%s\n",
                    j.dump(-1, ' ', false, nlohmann::json::error_handler_t::replace).c_str());
        std::fflush(stdout);
      }
    }
    const double el = now() - t0, rate = double(made) / el;
    std::fprintf(stderr, "batch: %lld/%lld samples, %.2f samples/min, ETA %s\n",
                 (long long)(before + made), (long long)total, rate * 60,
                 hms(double(int64_t(todo.size()) - made) / rate).c_str());
  }
  std::fprintf(stderr, "batch: shard %s complete: %lld samples in %s (%lld made in %.1f s)\n",
               shard.name().c_str(), (long long)total, D.c_str(), (long long)made, now() - t0);
}

// batch --merge D: every (id, k) of the job exactly once over the shards' manifests, each
// file present with its checksum; then D/manifest.jsonl in job order.
void run_merge(const std::string& D) {
  const std::string job_path = D + "/job.json";
  bool ok = fs::is_regular_file(job_path);
  if (!ok) throw Error("--merge " + D + ": no job.json (not a batch output folder?)");
  std::vector<uint8_t> jb = read_file(job_path);
  if (jb.size() > size_t(4 * kMaxFileBytes)) throw Error(job_path + ": too large");
  const Job job = parse_job(std::string(jb.begin(), jb.end()), job_path);
  const std::regex name_re("manifest\\.([0-9]{1,6})-of-([0-9]{1,6})\\.jsonl");
  std::vector<std::string> manifests;
  for (const auto& e : fs::directory_iterator(D)) {
    const std::string n = e.path().filename().string();
    std::smatch mm;
    if (!std::regex_match(n, mm, name_re)) continue;
    if (std::stoll(mm[2].str()) != job.shards || std::stoll(mm[1].str()) >= job.shards)
      throw Error("--merge " + D + ": " + n + " is not a shard of this job's " +
                  std::to_string(job.shards));
    manifests.push_back(n);
  }
  std::sort(manifests.begin(), manifests.end());
  std::map<std::pair<std::string, int64_t>, const Prompt*> expect;
  for (const Prompt& p : job.prompts)
    for (int64_t k = 0; k < p.samples; ++k) expect[{p.id, k}] = &p;
  struct Found {
    Record r;
    std::string where;
  };
  std::map<std::pair<std::string, int64_t>, Found> found;
  int64_t torn = 0;
  for (const std::string& n : manifests) {
    ManifestText mt = read_manifest(D + "/" + n);
    torn += mt.torn;
    for (size_t i = 0; i < mt.records.size(); ++i) {
      const Record& r = mt.records[i];
      const std::string where = n + " line " + std::to_string(mt.line_of[i]);
      auto e = expect.find({r.id, r.k});
      if (e == expect.end())
        throw Error("--merge " + D + ": " + where + ": sample " + r.id + "/" + std::to_string(r.k) +
                    " is not part of the job");
      if (!same_sample(r, expected_record(job, *e->second, r.k)))
        throw Error("--merge " + D + ": " + where + ": sample " + r.id + "/" + std::to_string(r.k) +
                    " does not match the job's settings");
      auto [it, fresh] = found.insert({{r.id, r.k}, {r, where}});
      if (!fresh)
        throw Error("--merge " + D + ": sample " + r.id + "/" + std::to_string(r.k) +
                    " appears twice (" + it->second.where + " and " + where + ")");
      for (const OutFile& f : r.files)
        if (!file_matches(D + "/" + f.path, f.sha256))
          throw Error("--merge " + D + ": " + where + ": " + f.path +
                      " is missing or does not match its sha256");
    }
  }
  std::vector<std::string> lines;
  int64_t missing = 0, j = 0;
  std::string first;
  std::set<int64_t> shards_missing;
  for (const Prompt& p : job.prompts)
    for (int64_t k = 0; k < p.samples; ++k, ++j) {
      auto it = found.find({p.id, k});
      if (it == found.end()) {
        if (!missing++) first = p.id + "/" + std::to_string(k);
        shards_missing.insert(j % job.shards);
        continue;
      }
      lines.push_back(record_json(it->second.r));
    }
  if (missing) {
    std::string sh;
    for (int64_t s : shards_missing) {
      if (sh.size() > 60) {
        sh += ", ...";
        break;
      }
      sh += (sh.empty() ? "" : ", ") + std::to_string(s);
    }
    throw Error("--merge " + D + ": " + std::to_string(missing) + " of " + std::to_string(j) +
                " samples are missing (first " + first + "): rerun shard(s) " + sh + " of " +
                std::to_string(job.shards) +
                (torn ? " (a manifest ends in a cut-off line: a shard was stopped)" : ""));
  }
  std::string text;
  for (const std::string& l : lines) text += l + "\n";
  write_text_durable(D + "/manifest.jsonl", text);
  std::fprintf(stderr, "batch: merged %lld samples from %zu manifests into %s/manifest.jsonl\n",
               (long long)j, manifests.size(), D.c_str());
}

}  // namespace

void add_batch(CLI::App& app) {
  auto* sub = app.add_subcommand(
      "batch",
      "many samples from a JSONL prompts file into a folder: resumable, sharded (Slurm job "
      "arrays), deterministic; --merge checks and merges the shards");
  static BatchArgs a;
  sub->add_option("--model", a.model,
                  "model file (default: the embedded synthetic 'transformer' model)");
  sub->add_option("--prompts", a.prompts,
                  "JSONL, one object per line: {\"id\": \"...\", \"text\": \"...\", \"frames\": "
                  "210, \"samples\": 1} (frames, samples optional; ids become folder names)");
  sub->add_option("--out-dir", a.out_dir,
                  "output folder D: D/<id>/<k>.npy (T, 2, 262) motion, D/<id>/<k>.joints.npy "
                  "(2, T, 22, 3), D/manifest.<i>-of-<n>.jsonl, D/job.json");
  sub->add_option("--merge", a.merge,
                  "check that every sample of the job in this folder is present exactly once "
                  "and verifies, then write D/manifest.jsonl (no other option)");
  a.samples_opt = sub->add_option("--samples-per-prompt", a.samples,
                                  "samples of every prompt (overrides the lines' \"samples\")");
  a.frames_opt = sub->add_option("--frames", a.frames,
                                 "frames of every prompt, 1 to " + std::to_string(tmo::kMaxFrames) +
                                     " (overrides the lines' "
                                     "\"frames\"; default: the lines', else the model's 210)");
  add_sampler_option(sub, a.sampler);
  a.steps_opt = sub->add_option("--steps", a.steps,
                                "sampler steps K (ddim: the official \"ddimK\" rule; dpmpp-2m: 1 "
                                "to 999; default: the model's, 50)");
  a.cfg_opt = sub->add_option("--cfg", a.cfg, "guidance weight >= 0 (default: the model's, 3.5)");
  sub->add_option("--precision", a.precision, "fp32 | bf16")->capture_default_str();
  sub->add_option("--formats", a.formats,
                  "outputs, comma-separated: npy (motion), joints, bvh (one file per person), "
                  "smpl (SMPL-H parameters, .npz per person); docs/motion-format.md")
      ->capture_default_str();
  sub->add_flag("--foot-lock", a.foot_lock,
                "bvh / smpl: pin each foot where its contact feature is > 0.5 (as generate)");
  sub->add_flag("--template-lengths", a.template_lengths,
                "bvh / smpl: keep the SMPL template's bone lengths (as generate)");
  sub->add_option("--batch", a.batch,
                  "samples per network batch, 1 to 64 (mixed lengths share a batch by their "
                  "valid-length masks; changes no byte of the output)")
      ->capture_default_str();
  sub->add_option("--seed", a.seed,
                  "job seed S: sample k of prompt id gets seed mix(mix(mix(S) ^ fnv1a64(id)) ^ "
                  "k) (README, \"batch\"), whatever the sharding, batch or threads")
      ->capture_default_str();
  sub->add_option("--threads", a.threads, "worker threads (default, 0: all cores)");
  sub->add_option("--shard", a.shard,
                  "i/n: take work items i, i+n, i+2n, ... (default: from SLURM_ARRAY_TASK_ID, "
                  "_MIN and _COUNT when set, else 0/1)");
  sub->add_flag("--json-progress", a.json_progress,
                "one JSON line per finished sample on stdout (for supervisors)");
  sub->callback([] {
    if (!a.merge.empty()) {
      if (!a.prompts.empty() || !a.out_dir.empty())
        throw CLI::ValidationError("--merge", "--merge D takes no --prompts or --out-dir");
      run_merge(a.merge);
      return;
    }
    run_batch(a);
  });
}

}  // namespace tmo::cli
