// `timotion batch`: the job — the prompts file, its work items, their seeds and shards.
// Everything here is pure (no model, no files written) so that it is unit-tested alone
// (tests/test_batch.cpp).
#pragma once
#include <cstdint>
#include <functional>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json_fwd.hpp>

#include "diffusion/limits.h"

namespace tmo::cli::batch {

// Bounds of the prompts file: a reader of outside bytes is bounded in time and memory.
constexpr int64_t kMaxFileBytes = 64ll << 20;  // 64 MiB
constexpr int64_t kMaxLines = 1000000;
constexpr int64_t kMaxLineBytes = 65536;
constexpr int64_t kMaxTextBytes = 4096;  // CLIP keeps 77 tokens of it anyway
constexpr int64_t kMaxIdBytes = 100;
constexpr int64_t kMaxFrames = diff::kMaxFrames;  // 1000, as generate --frames
constexpr int64_t kMaxSamplesPerPrompt = 100000;
constexpr int64_t kMaxItems = 10000000;  // (prompt, sample) pairs of one job

struct Prompt {
  std::string id, text;
  int64_t frames = 0, samples = 0;
  int64_t line = 0;  // 1-based line of the prompts file
};

struct PromptDefaults {
  int64_t frames = 210;          // for lines without "frames" (the model's default)
  int64_t frames_override = 0;   // > 0: every prompt gets these frames (--frames)
  int64_t samples_override = 0;  // > 0: every prompt gets this many samples (--samples-per-prompt)
};

// Why `id` is not a safe folder name, or "" when it is. Safe: 1 to kMaxIdBytes bytes, no '/'
// or '\\', no control characters (< 0x20, 0x7f), no leading '.' (so never "." or ".."), no
// leading or trailing space, not ending in ".json" / ".jsonl" (the names of the job's own files
// in the output folder) and without ".tmp" (the atomic writer's temporary files).
std::string id_problem(const std::string& id);

// Parses the JSONL text of a prompts file: one object {"id", "text", "frames"?, "samples"?} per
// line; blank lines are skipped; a UTF-8 byte-order mark and "\r\n" line ends are accepted. All
// of it is checked before anything runs: the first problem throws tmo::Error
// "<name> line N: ..." (or "<name>: ..." for the file as a whole).
std::vector<Prompt> parse_prompts(std::string_view text, const std::string& name,
                                  const PromptDefaults& d);
// The same from a file, refusing files larger than kMaxFileBytes before reading them.
std::vector<Prompt> read_prompts(const std::string& path, const PromptDefaults& d);

// The seed of sample k of prompt `id` under --seed S: SplitMix64's output function mix(z)
// (z += 0x9e3779b97f4a7c15, then the two xor-shift-multiply rounds) chained as
//   seed = mix(mix(mix(S) ^ fnv1a64(id)) ^ k)
// where fnv1a64 is 64-bit FNV-1a over the id's UTF-8 bytes. It depends on (S, id, k) only; the
// sample's initial noise x_T (frames, 524) is diff::Rng(seed).normal, which is exactly what
// `timotion generate --seed <seed> --frames <frames> --text <text>` draws for one prompt.
uint64_t fnv1a64(std::string_view s);
uint64_t mix64(uint64_t z);
uint64_t sample_seed(uint64_t seed, const std::string& id, int64_t k);

// Shard i of n: the work items j (numbered prompt by prompt, sample by sample, from 0) with
// j % n == i.
struct Shard {
  int64_t i = 0, n = 1;
  std::string from = "default";  // "--shard", "SLURM_ARRAY_TASK_*" or "default"
  std::string name() const;      // "i-of-n", as in manifest.<name>.jsonl
};
// "i/n", 0 <= i < n <= 100000.
Shard parse_shard(const std::string& s);
// From SLURM_ARRAY_TASK_ID, _MIN and _COUNT (i = ID - MIN, n = COUNT) when ID is set;
// `env` looks a variable up (nullptr when unset). Throws when they are incomplete or do not
// describe an array with step 1.
bool shard_from_env(const std::function<const char*(const char*)>& env, Shard& out);

struct Item {
  int64_t prompt = 0;  // index into the prompts
  int64_t k = 0;       // sample number within its prompt
  int64_t index = 0;   // j: position in the whole job
};
int64_t total_items(const std::vector<Prompt>& prompts);
std::vector<Item> shard_items(const std::vector<Prompt>& prompts, const Shard& s);

// The output formats, in their canonical order.
const std::vector<std::string>& output_formats();  // npy, joints, bvh, smpl
// The file names of output `format` of sample k: "<k>.npy" (motion (T, 2, 262)),
// "<k>.joints.npy" ((2, T, 22, 3)), "<k>.p1.bvh" and "<k>.p2.bvh" (one per person),
// "<k>.p1.npz" and "<k>.p2.npz" (SMPL-H parameters per person). All start with "<k>.".
std::vector<std::string> output_names(int64_t k, const std::string& format);

// How a job's samples are drawn: job.json and every manifest record state it.
struct Sampling {
  std::string sampler = "ddim";
  int64_t steps = 50;
  double cfg = 3.5;
  std::string precision = "fp32";
};
// A seed as job.json and the manifest write it (a uint64 does not survive a JSON double): 1 to
// 20 decimal digits, at most 2^64 - 1. False when `s` is not one.
bool parse_seed(const std::string& s, uint64_t& seed);
// Adds "sampler", "steps", "cfg", "precision" to a JSON object, in that order.
void put_sampling(nlohmann::ordered_json& o, const Sampling& s);
// "it was made with --steps 10 and this run has 50" for the first setting that differs ("" when
// none does); cfg compares as written (JSON).
std::string sampling_difference(const Sampling& made, const Sampling& now);

// The job as D/job.json records it: the prompts and everything that changes a sample's bytes,
// and the shard count (a folder is filled by one sharding, so that no sample is made twice).
// The network batch size and the thread count are not part of it: they change no byte.
struct Job {
  std::vector<Prompt> prompts;
  int64_t shards = 1;
  uint64_t seed = 0;
  Sampling sampling;
  std::vector<std::string> formats;                  // of output_formats(), in its order
  bool foot_lock = false, template_lengths = false;  // the bvh / smpl exporters' options
  std::string model;  // what identifies the model (source, size, config hash)
};
std::string job_json(const Job& j);
// Parses and checks a job file (its ids again for safety); throws "<name>: ..." when it is not one.
Job parse_job(std::string_view text, const std::string& name);
// What differs between the job of a folder and this run's, as an error message tail; "" when
// they are the same job.
std::string job_difference(const Job& folder, const Job& run);

}  // namespace tmo::cli::batch
