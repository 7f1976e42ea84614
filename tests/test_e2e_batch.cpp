// `timotion batch` end to end on tiny synthetic models: the same bytes for any network batch
// size (mixed lengths in one batch), thread count and sharding; a sample reproduced by
// `generate --seed <its manifest seed>`; resuming after a crash (torn manifest line, leftover
// temporary files, a missing and a corrupted output) and after kill -9; merge's checks; the
// one-line errors of bad input, with nothing run. (The real Slurm run: tools/slurm/test_slurm.sh.)
#include <signal.h>
#include <sys/wait.h>
#include <unistd.h>

#include <chrono>
#include <filesystem>
#include <fstream>
#include <map>
#include <nlohmann/json.hpp>
#include <regex>
#include <sstream>
#include <thread>

#include "graph/npy.h"
#include "support/cli_failure.h"
#include "support/support.h"

namespace fs = std::filesystem;
using tmo::test::run;
using tmo::test::shell_quote;

namespace {

// Commands run without a surrounding Slurm job's array variables (the suite may run in one),
// or with the ones given ("SLURM_ARRAY_TASK_ID=1 ...").
std::string exe(const std::string& slurm = "") {
  return "env -u SLURM_ARRAY_TASK_ID -u SLURM_ARRAY_TASK_MIN -u SLURM_ARRAY_TASK_COUNT " + slurm +
         " " + shell_quote(tmo::test::timotion_exe());
}

const std::string& model(const std::string& preset = "tiny-transformer") {
  static std::map<std::string, std::string> made;
  auto it = made.find(preset);
  if (it != made.end()) return it->second;
  const std::string p = tmo::test::temp_dir() + "/" + preset + ".safetensors";
  auto r = run(exe() + " make-model --preset " + preset + " --seed 3 --out " + shell_quote(p));
  EXPECT_EQ(r.code, 0) << r.err;
  return made[preset] = p;
}

// 5 prompts, 8 samples, lengths 12 to 30: network batches mix lengths.
const char* kPrompts =
    "{\"id\": \"hug\", \"text\": \"two people hug\", \"frames\": 17, \"samples\": 2}\n"
    "{\"id\": \"push\", \"text\": \"one pushes the other\", \"frames\": 30}\n"
    "\n"
    "{\"id\": \"dance-1\", \"text\": \"they dance\", \"frames\": 23, \"samples\": 3}\n"
    "{\"id\": \"walk\", \"text\": \"they walk side by side\", \"frames\": 30}\n"
    "{\"id\": \"caf\xC3\xA9\", \"text\": \"they sit down\", \"frames\": 12}\n";
constexpr int kItems = 8;

std::string write_prompts(const std::string& text) {
  const std::string p = tmo::test::temp_dir() + "/prompts.jsonl";
  std::ofstream(p, std::ios::binary) << text;
  return p;
}

std::string batch_cmd(const std::string& prompts, const std::string& D, const std::string& extra,
                      const std::string& m = model(), const std::string& slurm = "") {
  return exe(slurm) + " batch --model " + shell_quote(m) + " --prompts " + shell_quote(prompts) +
         " --out-dir " + shell_quote(D) +
         (extra.find("--steps") == std::string::npos ? " --steps 3" : "") +
         (extra.find("--formats") == std::string::npos ? " --formats npy,joints " : " ") + extra;
}

std::string slurp(const std::string& p) {
  std::ifstream f(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), {});
}

// Every output file under D (relative path -> bytes); the job's own files left out.
std::map<std::string, std::string> outputs(const std::string& D) {
  std::map<std::string, std::string> m;
  for (auto& e : fs::recursive_directory_iterator(D)) {
    if (!e.is_regular_file()) continue;
    const std::string rel = fs::relative(e.path(), D).string();
    if (rel.find('/') == std::string::npos) continue;
    m[rel] = slurp(e.path().string());
  }
  return m;
}

int temporaries(const std::string& D) {
  int n = 0;
  for (auto& e : fs::recursive_directory_iterator(D))
    n += e.path().filename().string().find(".tmp") != std::string::npos;
  return n;
}

// The merged manifest's records without their times (what must not depend on how it was run).
std::vector<std::string> records(const std::string& D) {
  std::vector<std::string> out;
  std::istringstream in(slurp(D + "/manifest.jsonl"));
  for (std::string l; std::getline(in, l);) {
    nlohmann::json j = nlohmann::json::parse(l);
    EXPECT_TRUE(j.contains("seconds")) << l;
    j.erase("seconds");
    out.push_back(j.dump());
  }
  return out;
}

void merge_ok(const std::string& D) {
  auto r = run(exe() + " batch --merge " + shell_quote(D));
  ASSERT_EQ(r.code, 0) << r.err;
}

// The unsharded run at --batch 1 every comparison is against.
const std::string& reference() {
  static std::string D = [] {
    std::string d = tmo::test::temp_dir() + "/ref";
    auto r = run(batch_cmd(write_prompts(kPrompts), d, "--batch 1 --threads 2"));
    EXPECT_EQ(r.code, 0) << r.err;
    merge_ok(d);
    return d;
  }();
  return D;
}

void expect_same_as_reference(const std::string& D, const std::string& what) {
  const auto want = outputs(reference()), got = outputs(D);
  EXPECT_EQ(want.size(), size_t(2 * kItems));
  ASSERT_EQ(got.size(), want.size()) << what;
  for (const auto& [path, bytes] : want) {
    auto it = got.find(path);
    ASSERT_NE(it, got.end()) << what << ": " << path << " missing";
    EXPECT_TRUE(it->second == bytes) << what << ": " << path << " differs";
  }
  EXPECT_EQ(records(D), records(reference())) << what;
  EXPECT_EQ(temporaries(D), 0) << what;
}

// Runs batch on `prompts` once per option set in `extras`: each run exits 0 and writes
// `files` output files, the same bytes every time. *first: those outputs; *D1: the first
// run's folder.
void same_bytes_each_run(const std::string& prompts, const std::vector<std::string>& extras,
                         size_t files, std::map<std::string, std::string>* first,
                         std::string* D1 = nullptr) {
  for (const std::string& extra : extras) {
    const std::string D = tmo::test::temp_dir() + "/o";
    auto r = run(batch_cmd(prompts, D, extra));
    ASSERT_EQ(r.code, 0) << r.err;
    auto got = outputs(D);
    EXPECT_EQ(got.size(), files) << extra;
    if (first->empty()) {
      *first = got;
      if (D1) *D1 = D;
    } else {
      EXPECT_TRUE(got == *first) << extra;
    }
  }
}

TEST(BatchE2E, SameBytesForAnyBatchSizeAndThreads) {
  const std::string prompts = write_prompts(kPrompts);
  ASSERT_EQ(records(reference()).size(), size_t(kItems));
  for (const char* extra : {"--batch 3", "--batch 8 --threads 1"}) {
    const std::string D = tmo::test::temp_dir() + "/o";
    auto r = run(batch_cmd(prompts, D, extra));
    ASSERT_EQ(r.code, 0) << r.err;
    merge_ok(D);
    expect_same_as_reference(D, extra);
  }
}

// DPM-Solver++(2M) too: the same bytes at any batch size, and `generate` with a sample's seed.
TEST(BatchE2E, DpmSolverSameBytesForAnyBatchSizeAndAsGenerate) {
  const std::string prompts = write_prompts(kPrompts);
  std::map<std::string, std::string> first;
  std::string D1;
  ASSERT_NO_FATAL_FAILURE(same_bytes_each_run(
      prompts, {"--sampler dpmpp-2m --steps 4 --batch 1", "--sampler dpmpp-2m --steps 4 --batch 3"},
      2 * kItems, &first, &D1));
  std::istringstream in(slurp(D1 + "/manifest.0-of-1.jsonl"));
  std::string l;
  ASSERT_TRUE(std::getline(in, l));
  auto j = nlohmann::json::parse(l);
  EXPECT_EQ(j["sampler"], "dpmpp-2m");
  const std::string dir = tmo::test::temp_dir();
  auto r = run(exe() + " generate --model " + shell_quote(model()) +
               " --sampler dpmpp-2m --steps 4 --text " + shell_quote(j["text"].get<std::string>()) +
               " --frames " + std::to_string(j["frames"].get<int>()) + " --seed " +
               j["seed"].get<std::string>() + " --out " + shell_quote(dir + "/m.npy"));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_EQ(tmo::read_npy(dir + "/m.npy").f32,
            tmo::read_npy(D1 + "/" + j["files"][0]["path"].get<std::string>()).f32);
}

// The animation exports (bvh, smpl, with --foot-lock) of a batch: the same bytes at any batch
// size, and those `generate --bvh --smpl` writes for the sample's seed.
TEST(BatchE2E, ExportsSameBytesForAnyBatchSizeAndAsGenerate) {
  const std::string prompts = write_prompts(kPrompts);
  std::map<std::string, std::string> first;
  std::string D1;
  ASSERT_NO_FATAL_FAILURE(same_bytes_each_run(prompts,
                                              {"--formats npy,bvh,smpl --foot-lock --batch 1",
                                               "--formats smpl,bvh,npy --foot-lock --batch 3"},
                                              5 * kItems, &first, &D1));  // npy, 2 bvh, 2 npz
  merge_ok(D1);
  EXPECT_TRUE(first.count("hug/1.p2.bvh") && first.count("dance-1/2.p1.npz"));
  const std::string job = slurp(D1 + "/job.json");
  EXPECT_NE(job.find("\"formats\":[\"npy\",\"bvh\",\"smpl\"],\"foot_lock\":true"),
            std::string::npos)
      << job;
  std::istringstream in(slurp(D1 + "/manifest.jsonl"));
  int checked = 0;
  for (std::string l; std::getline(in, l);) {
    auto j = nlohmann::json::parse(l);
    if (j["id"] != "push") continue;
    ASSERT_EQ(j["files"].size(), 5u);
    const std::string dir = tmo::test::temp_dir();
    auto r =
        run(exe() + " generate --model " + shell_quote(model()) + " --steps 3 --text " +
            shell_quote(j["text"].get<std::string>()) + " --frames " +
            std::to_string(j["frames"].get<int>()) + " --seed " + j["seed"].get<std::string>() +
            " --out " + shell_quote(dir + "/m.npy") + " --bvh " + shell_quote(dir + "/b") +
            " --smpl " + shell_quote(dir + "/s") + " --foot-lock");
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_TRUE(slurp(dir + "/b_0_p1.bvh") == first["push/0.p1.bvh"]);
    EXPECT_TRUE(slurp(dir + "/b_0_p2.bvh") == first["push/0.p2.bvh"]);
    EXPECT_TRUE(slurp(dir + "/s_0_p1.npz") == first["push/0.p1.npz"]);
    EXPECT_TRUE(slurp(dir + "/s_0_p2.npz") == first["push/0.p2.npz"]);
    ++checked;
  }
  EXPECT_EQ(checked, 1);
  // the exporters' options are part of the job
  auto r = run(batch_cmd(prompts, D1, "--formats npy,bvh,smpl"));
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("it was made with --foot-lock on and this run has off"), std::string::npos)
      << r.err;
}

// bf16 matrix products (and bf16 attention) are as independent of the batch.
TEST(BatchE2E, SameBytesForAnyBatchSizeInBf16) {
  const std::string prompts = write_prompts(kPrompts);
  std::map<std::string, std::string> first;
  ASSERT_NO_FATAL_FAILURE(same_bytes_each_run(
      prompts, {"--precision bf16 --batch 1", "--precision bf16 --batch 3"}, 2 * kItems, &first));
  EXPECT_FALSE(first == outputs(reference())) << "bf16 gave the float32 bytes";
}

TEST(BatchE2E, UnionOfShardsEqualsTheUnshardedRun) {
  const std::string prompts = write_prompts(kPrompts), D = tmo::test::temp_dir() + "/o";
  for (int i = 0; i < 3; ++i) {
    auto r = run(batch_cmd(prompts, D, "--batch 2 --shard " + std::to_string(i) + "/3"));
    ASSERT_EQ(r.code, 0) << r.err;
    EXPECT_TRUE(fs::exists(D + "/manifest." + std::to_string(i) + "-of-3.jsonl"));
  }
  merge_ok(D);
  expect_same_as_reference(D, "3 shards");
  // shard i takes work items i, i + 3, ...: items 0, 3, 6 are hug/0, dance-1/0, walk/0
  std::istringstream in(slurp(D + "/manifest.0-of-3.jsonl"));
  std::multiset<std::string> got;
  for (std::string l; std::getline(in, l);) {
    auto j = nlohmann::json::parse(l);
    got.insert(j["id"].get<std::string>() + "/" + std::to_string(j["k"].get<int>()));
  }
  EXPECT_EQ(got, (std::multiset<std::string>{"hug/0", "dance-1/0", "walk/0"}));
  // a SLURM_ARRAY_TASK_* shard is the same as --shard: shard 1 again, all done before
  auto r = run(batch_cmd(prompts, D, "", model(),
                         "SLURM_ARRAY_TASK_ID=4 SLURM_ARRAY_TASK_MIN=3 SLURM_ARRAY_TASK_COUNT=3"));
  EXPECT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("shard 1-of-3 (SLURM_ARRAY_TASK_*): 3 of 8 samples, 3 done before"),
            std::string::npos)
      << r.err;
}

// A sample is `generate --seed <manifest seed>` of its prompt: the same numbers.
TEST(BatchE2E, EachSampleIsGenerateWithItsSeed) {
  std::istringstream in(slurp(reference() + "/manifest.jsonl"));
  int checked = 0;
  for (std::string l; std::getline(in, l);) {
    auto j = nlohmann::json::parse(l);
    if (j["id"] != "dance-1" || j["k"] != 2) continue;
    const std::string dir = tmo::test::temp_dir();
    auto r =
        run(exe() + " generate --model " + shell_quote(model()) + " --steps 3 --text " +
            shell_quote(j["text"].get<std::string>()) + " --frames " +
            std::to_string(j["frames"].get<int>()) + " --seed " + j["seed"].get<std::string>() +
            " --out " + shell_quote(dir + "/m.npy") + " --joints " + shell_quote(dir + "/j.npy"));
    ASSERT_EQ(r.code, 0) << r.err;
    tmo::NpyArray gm = tmo::read_npy(dir + "/m.npy"),
                  bm = tmo::read_npy(reference() + "/dance-1/2.npy");
    tmo::NpyArray gj = tmo::read_npy(dir + "/j.npy"),
                  bj = tmo::read_npy(reference() + "/dance-1/2.joints.npy");
    EXPECT_EQ(bm.shape_str(), "(23, 2, 262)");
    EXPECT_EQ(bj.shape_str(), "(2, 23, 22, 3)");
    EXPECT_EQ(gm.f32, bm.f32);
    EXPECT_EQ(gj.f32, bj.f32);
    ++checked;
  }
  EXPECT_EQ(checked, 1);
}

// The RWKV mixer defines no padding: batches hold equal lengths only, with the same bytes.
TEST(BatchE2E, ScanMixerBatchesEqualLengthsOnly) {
  const std::string prompts = write_prompts(
      "{\"id\": \"a\", \"text\": \"two people hug\", \"frames\": 20, \"samples\": 2}\n"
      "{\"id\": \"b\", \"text\": \"they dance\", \"frames\": 14}\n"
      "{\"id\": \"c\", \"text\": \"one walks away\", \"frames\": 20}\n");
  const std::string D1 = tmo::test::temp_dir() + "/o", D3 = tmo::test::temp_dir() + "/o";
  auto r = run(batch_cmd(prompts, D1, "--batch 1", model("tiny-rwkv")));
  ASSERT_EQ(r.code, 0) << r.err;
  r = run(batch_cmd(prompts, D3, "--batch 3", model("tiny-rwkv")));
  ASSERT_EQ(r.code, 0) << r.err;
  // 14 frames alone, then the three of 20 together
  EXPECT_NE(r.err.find("batch: 1/4 samples"), std::string::npos) << r.err;
  EXPECT_NE(r.err.find("batch: 4/4 samples"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find("batch: 2/4 samples"), std::string::npos) << r.err;
  EXPECT_EQ(outputs(D1), outputs(D3));
  EXPECT_EQ(outputs(D1).size(), 8u);
}

// What a crash leaves — a manifest line cut off mid-append, temporary files, an output that
// vanished, an output with a flipped byte — is redone on resume, and nothing else.
TEST(BatchE2E, ResumeRedoesWhatACrashLeft) {
  const std::string prompts = write_prompts(kPrompts), D = tmo::test::temp_dir() + "/o";
  auto r = run(batch_cmd(prompts, D, "--batch 4"));
  ASSERT_EQ(r.code, 0) << r.err;
  const std::string mp = D + "/manifest.0-of-1.jsonl";
  std::string m = slurp(mp);
  std::vector<std::string> lines;
  {
    std::istringstream in(m);
    for (std::string l; std::getline(in, l);) lines.push_back(l);
  }
  ASSERT_EQ(lines.size(), size_t(kItems));
  // which samples lines 0 and 1 describe: one loses a file, the other gets a flipped byte
  auto file_of = [](const std::string& l, int f) {
    return nlohmann::json::parse(l)["files"][f]["path"].get<std::string>();
  };
  fs::remove(D + "/" + file_of(lines[0], 0));
  {
    std::fstream f(D + "/" + file_of(lines[1], 1), std::ios::in | std::ios::out | std::ios::binary);
    f.seekg(200);
    const char c = char(f.get());
    f.seekp(200);
    f.put(char(c ^ 0x5a));
  }
  // the last line cut in the middle; leftover temporaries of an interrupted write
  std::ofstream(mp, std::ios::binary | std::ios::trunc)
      << m.substr(0, m.size() - lines.back().size() / 2 - 1);
  std::ofstream(D + "/hug/1.npy.tmp.4242") << "partial";
  std::ofstream(D + "/walk/0.joints.npy.tmp.99") << "partial";
  r = run(batch_cmd(prompts, D, "--batch 3"));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("8 of 8 samples, 5 done before, a cut-off manifest line dropped, 2 "
                       "unverified manifest lines dropped"),
            std::string::npos)
      << r.err;
  EXPECT_NE(r.err.find("removed 2 temporary files"), std::string::npos) << r.err;
  merge_ok(D);
  expect_same_as_reference(D, "resumed");
  // once more: nothing to do, nothing made
  r = run(batch_cmd(prompts, D, "--batch 3"));
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.err.find("8 done before"), std::string::npos) << r.err;
  EXPECT_EQ(r.err.find("made in"), std::string::npos) << r.err;
  const std::string after = slurp(mp);
  EXPECT_EQ(std::count(after.begin(), after.end(), '\n'), kItems);
  // a damaged line inside the manifest is not what a crash leaves: an error saying what to do
  std::ofstream(mp, std::ios::binary | std::ios::trunc)
      << after.substr(0, after.find('\n') + 1) << "{\"id\": \"hug\", garbage\n"
      << after.substr(after.find('\n') + 1);
  r = run(batch_cmd(prompts, D, "--batch 3"));
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("manifest.0-of-1.jsonl line 2: not a manifest record (not valid JSON) "
                       "(delete that line and rerun"),
            std::string::npos)
      << r.err;
}

// kill -9 of a plain run at some point mid-run, then the same command again: the result is that
// of an uninterrupted run, byte for byte, manifest included (but for the times).
TEST(BatchE2E, KillNineThenResumeEqualsAnUninterruptedRun) {
  std::string text;
  for (int i = 0; i < 12; ++i)
    text += "{\"id\": \"p" + std::to_string(i) + "\", \"text\": \"two people, take " +
            std::to_string(i) + "\", \"frames\": " + std::to_string(40 + 3 * i) + "}\n";
  const std::string prompts = write_prompts(text);
  const std::string ref = tmo::test::temp_dir() + "/ref", D = tmo::test::temp_dir() + "/o";
  const std::string extra = "--batch 2 --threads 1";
  auto r = run(batch_cmd(prompts, ref, extra));
  ASSERT_EQ(r.code, 0) << r.err;
  merge_ok(ref);

  const std::string cmd = "exec " + batch_cmd(prompts, D, extra) + " 2>/dev/null";
  pid_t pid = fork();
  ASSERT_GE(pid, 0);
  if (pid == 0) {
    execl("/bin/sh", "sh", "-c", cmd.c_str(), (char*)nullptr);
    _exit(127);
  }
  // wait for 3 finished samples (of 12), then kill it wherever it is
  const std::string mp = D + "/manifest.0-of-1.jsonl";
  auto deadline = std::chrono::steady_clock::now() + std::chrono::seconds(120);
  bool running = true;
  while (std::chrono::steady_clock::now() < deadline) {
    const std::string m = slurp(mp);
    if (std::count(m.begin(), m.end(), '\n') >= 3) break;
    int st;
    if (waitpid(pid, &st, WNOHANG) == pid) {
      running = false;
      break;
    }
    std::this_thread::sleep_for(std::chrono::milliseconds(5));
  }
  ASSERT_TRUE(running) << "the run ended before it could be killed";
  ASSERT_EQ(kill(pid, SIGKILL), 0);
  int st = 0;
  waitpid(pid, &st, 0);
  ASSERT_TRUE(WIFSIGNALED(st) && WTERMSIG(st) == SIGKILL) << "it finished before the kill";
  const std::string cut = slurp(mp);
  EXPECT_LT(std::count(cut.begin(), cut.end(), '\n'), 12) << "the run was complete";

  r = run(batch_cmd(prompts, D, extra));
  ASSERT_EQ(r.code, 0) << r.err;
  merge_ok(D);
  EXPECT_EQ(outputs(D), outputs(ref));
  EXPECT_EQ(records(D), records(ref));
  EXPECT_EQ(temporaries(D), 0);
}

TEST(BatchE2E, MergeFindsMissingDuplicateAndCorruptSamples) {
  const std::string prompts = write_prompts(kPrompts), D = tmo::test::temp_dir() + "/o";
  for (int i : {0, 2}) {
    auto r = run(batch_cmd(prompts, D, "--batch 3 --shard " + std::to_string(i) + "/3"));
    ASSERT_EQ(r.code, 0) << r.err;
  }
  auto merge = [&] { return run(exe() + " batch --merge " + shell_quote(D)); };
  auto r = merge();
  EXPECT_EQ(r.code, 1);
  EXPECT_TRUE(std::regex_search(
      r.err, std::regex("timotion: --merge .*: 3 of 8 samples are missing \\(first hug/1\\): "
                        "rerun shard\\(s\\) 1 of 3\n$")))
      << r.err;
  EXPECT_FALSE(fs::exists(D + "/manifest.jsonl"));
  r = run(batch_cmd(prompts, D, "--batch 3 --shard 1/3"));
  ASSERT_EQ(r.code, 0) << r.err;
  // a line of shard 0 copied into shard 2's manifest
  std::string m0 = slurp(D + "/manifest.0-of-3.jsonl");
  std::ofstream(D + "/manifest.2-of-3.jsonl", std::ios::app) << m0.substr(0, m0.find('\n') + 1);
  r = merge();
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("sample hug/0 appears twice (manifest.0-of-3.jsonl line 1 and "
                       "manifest.2-of-3.jsonl line 3)"),
            std::string::npos)
      << r.err;
  // resume of shard 2 drops the line that is not its own; then a corrupted file
  r = run(batch_cmd(prompts, D, "--batch 3 --shard 2/3"));
  ASSERT_EQ(r.code, 0) << r.err;
  std::ofstream(D + "/push/0.npy", std::ios::app) << "x";
  r = merge();
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("push/0.npy is missing or does not match its sha256"), std::string::npos)
      << r.err;
  r = run(batch_cmd(prompts, D, "--batch 3 --shard 2/3"));
  ASSERT_EQ(r.code, 0) << r.err;
  merge_ok(D);
  expect_same_as_reference(D, "merged after repairs");
  // a manifest of another sharding in the folder
  std::ofstream(D + "/manifest.0-of-2.jsonl") << "";
  r = merge();
  EXPECT_NE(r.err.find("manifest.0-of-2.jsonl is not a shard of this job's 3"), std::string::npos)
      << r.err;
}

TEST(BatchE2E, JsonProgressIsOneLinePerSample) {
  const std::string D = tmo::test::temp_dir() + "/o";
  auto r = run(batch_cmd(write_prompts(kPrompts), D, "--batch 3 --json-progress"));
  ASSERT_EQ(r.code, 0) << r.err;
  std::istringstream in(r.out);
  int n = 0;
  for (std::string l; std::getline(in, l); ++n) {
    auto j = nlohmann::json::parse(l);
    EXPECT_EQ(j["event"], "sample");
    EXPECT_EQ(j["done"], n + 1);
    EXPECT_EQ(j["total"], kItems);
    EXPECT_TRUE(j["id"].is_string() && j["k"].is_number_integer() && j["eta_seconds"].is_number() &&
                j["samples_per_min"].is_number());
  }
  EXPECT_EQ(n, kItems);
  EXPECT_TRUE(std::regex_search(
      r.err, std::regex("batch: 3/8 samples, [0-9.]+ samples/min, ETA [0-9]+:[0-9]{2}:[0-9]{2}")))
      << r.err;
}

TEST(BatchE2E, AFolderHoldsOneJob) {
  const std::string prompts = write_prompts(kPrompts), D = tmo::test::temp_dir() + "/o";
  auto r = run(batch_cmd(prompts, D, "--shard 0/3"));
  ASSERT_EQ(r.code, 0) << r.err;
  struct Case {
    std::string env, extra, want;
  };
  for (const Case& c : std::vector<Case>{
           {"", "--shard 1/3 --steps 4", "it was made with --steps 3 and this run has 4"},
           {"", "--shard 1/3 --seed 9", "it was made with --seed 0 and this run has 9"},
           {"", "--shard 1/3 --cfg 2", "--cfg 3.5 and this run has 2"},
           {"", "--shard 1/2", "started as 3 shards and this run is one of 2"},
           {"", "", "started as 3 shards and this run is one of 1"},
           // a resubmitted part of the array (sbatch --array=1): COUNT 1
           {"SLURM_ARRAY_TASK_ID=1 SLURM_ARRAY_TASK_MIN=1 SLURM_ARRAY_TASK_COUNT=1", "",
            "pass --shard i/3"},
       }) {
    r = run(batch_cmd(prompts, D, c.extra, model(), c.env));
    EXPECT_EQ(r.code, 1) << c.extra;
    EXPECT_NE(r.err.find("holds another job: "), std::string::npos) << r.err;
    EXPECT_NE(r.err.find(c.want), std::string::npos) << r.err;
  }
}

// Bad input: one line, exit 1 (2 for bad usage), and nothing run: the output folder is not
// even made.
TEST(BatchE2E, BadInputIsOneLineAndRunsNothing) {
  const std::string ok = "{\"id\": \"a\", \"text\": \"two people hug\", \"frames\": 20}\n";
  const std::string dir = tmo::test::temp_dir();
  std::ofstream(dir + "/file") << "x";
  struct Case {
    std::string prompts, extra;
    int code;
    std::string want;
  };
  const std::vector<Case> cases = {
      {ok + ok.substr(0, 20) + "\n" + ok, "", 1, "prompts.jsonl line 2: not valid JSON"},
      {ok + ok, "", 1, "line 2: duplicate id \"a\" \\(first on line 1\\)"},
      {"{\"id\": \"a\", \"text\": \"\"}\n", "", 1, "line 1: the text is empty"},
      {"{\"id\": \"a\", \"text\": \"t\", \"frames\": 1001}\n", "", 1,
       "line 1: \"frames\" 1001 is out of range \\(1 to 1000\\)"},
      {"{\"id\": \"../x\", \"text\": \"t\"}\n", "", 1, "id \"\\.\\./x\" is not a safe folder name"},
      {ok, "--frames 0", 2, "--frames must be 1 to 1000, not 0"},
      {ok, "--samples-per-prompt 0", 2, "--samples-per-prompt must be 1 to"},
      {ok, "--batch 0", 2, "--batch must be 1 to 64, not 0"},
      {ok, "--batch 65", 2, "--batch must be 1 to 64"},
      {ok, "--sampler dpm++", 2, "unknown sampler 'dpm\\+\\+' \\(samplers: ddim, dpmpp-2m\\)"},
      {ok, "--sampler dpmpp-2m --steps 1000", 2, "the dpmpp-2m sampler takes 1 to 999 steps"},
      {ok, "--formats npy,gif", 2,
       "--formats: unknown format 'gif' \\(formats: npy, joints, bvh, smpl\\)"},
      {ok, "--formats npy,", 2, "--formats: unknown format ''"},
      {ok, "--precision fp16", 2, "--precision must be fp32 or bf16"},
      {ok, "--cfg -1", 2, "--cfg must be 0 to 100, not -1"},
      {ok, "--cfg 101", 2, "--cfg must be 0 to 100, not 101"},
      {ok, "--steps 999", 2, "--steps 999"},
      {ok, "--shard 3/3", 2, "--shard 3/3: need 0 <= i < n"},
      {ok, "--shard x", 2, "--shard must be i/n"},
      {ok, "--bogus", 2, "--bogus"},  // usage errors exit 2 (the rows above too), files 1
      {ok, "--out-dir " + dir + "/file/sub", 1, "--out-dir .*/file/sub: cannot create"},
      {ok, "--out-dir " + dir + "/file", 1, "--out-dir .*/file is not a folder"},
      {ok, "--merge " + dir, 2, "--merge D takes no --prompts or --out-dir"},
  };
  for (const Case& c : cases) {
    const std::string C = tmo::test::temp_dir(), D = C + "/out";
    const std::string p = C + "/prompts.jsonl";
    std::ofstream(p, std::ios::binary) << c.prompts;
    std::string cmd =
        exe() + " batch --model " + shell_quote(model()) + " --prompts " + shell_quote(p) +
        (c.extra.find("--steps") == std::string::npos ? " --steps 3 " : " ") + c.extra;
    if (c.extra.find("--out-dir") == std::string::npos) cmd += " --out-dir " + shell_quote(D);
    auto r = run(cmd);
    SCOPED_TRACE(cmd);
    EXPECT_TRUE(tmo::test::fails_with_one_line(r, c.code, c.want));
    EXPECT_FALSE(fs::exists(D)) << "the output folder was made";
  }
  // SLURM_ARRAY_TASK_* that describe no shard
  const std::string C = tmo::test::temp_dir();
  std::ofstream(C + "/p.jsonl") << ok;
  auto r = run(batch_cmd(C + "/p.jsonl", C + "/out", "", model(),
                         "SLURM_ARRAY_TASK_ID=4 SLURM_ARRAY_TASK_MIN=0 SLURM_ARRAY_TASK_COUNT=3"));
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("is not an array 'MIN-MAX' with step 1"), std::string::npos) << r.err;
  EXPECT_FALSE(fs::exists(C + "/out"));
  // a folder that exists but cannot be written (not as root, who writes anyway)
  if (::geteuid() != 0) {
    fs::create_directories(C + "/ro");
    fs::permissions(C + "/ro", fs::perms::owner_read | fs::perms::owner_exec);
    r = run(batch_cmd(C + "/p.jsonl", C + "/ro", ""));
    EXPECT_EQ(r.code, 1);
    EXPECT_NE(r.err.find("is not writable"), std::string::npos) << r.err;
    fs::permissions(C + "/ro", fs::perms::owner_all);
  }
}

}  // namespace
