// The pure parts of `timotion batch` (tools/cli/batch_job, batch_manifest, sha256): SHA-256
// against published vectors and coreutils' sha256sum, the prompts reader's bounds and errors,
// the seed derivation against an independent implementation of its documented formula,
// sharding, manifest records and torn lines, the manifest lock, leftover temporary files.
#include <fcntl.h>
#include <unistd.h>

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <random>
#include <regex>
#include <set>

#include "kernels/error.h"
#include "support/support.h"
#include "tools/cli/batch_job.h"
#include "tools/cli/batch_manifest.h"
#include "tools/cli/sha256.h"

namespace fs = std::filesystem;
using namespace tmo::cli;
using namespace tmo::cli::batch;

namespace {

std::string sha(const std::string& s) { return sha256_hex(s.data(), s.size()); }

TEST(Sha256, PublishedVectors) {
  // FIPS 180-4 examples (NIST CSRC "SHA256.pdf", "SHA2_Additional.pdf")
  EXPECT_EQ(sha(""), "e3b0c44298fc1c149afbf4c8996fb92427ae41e4649b934ca495991b7852b855");
  EXPECT_EQ(sha("abc"), "ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad");
  EXPECT_EQ(sha("abcdbcdecdefdefgefghfghighijhijkijkljklmklmnlmnomnopnopq"),
            "248d6a61d20638b8e5c026930c3e6039a33ce45964ff2167f6ecedd419db06c1");
  EXPECT_EQ(sha(std::string(1000000, 'a')),
            "cdc76e5c9914fb9281a1c7e284d73e67f1809a48a497200e046d39ccc7112cd0");
}

// Every length around the 64-byte block and the 56-byte padding boundary, fed whole and in
// odd pieces, against coreutils' sha256sum on the same bytes (an independent implementation).
TEST(Sha256, EqualsSha256sumOnOddLengthsAndPieces) {
  if (tmo::test::run("command -v sha256sum").code != 0) GTEST_SKIP() << "sha256sum is absent";
  const std::string dir = tmo::test::temp_dir();
  std::mt19937 g(5);
  for (size_t n : {0, 1, 3, 55, 56, 57, 63, 64, 65, 119, 120, 127, 128, 129, 1000, 4097}) {
    std::string s(n, '\0');
    for (char& c : s) c = char(g());
    const std::string path = dir + "/b" + std::to_string(n);
    std::ofstream(path, std::ios::binary).write(s.data(), std::streamsize(n));
    auto r = tmo::test::run("sha256sum " + tmo::test::shell_quote(path));
    ASSERT_EQ(r.code, 0);
    const std::string want = r.out.substr(0, 64);
    EXPECT_EQ(sha(s), want) << n;
    EXPECT_EQ(sha256_file(path), want) << n;
    Sha256 h;
    for (size_t p = 0, step = 1; p < n; p += step, step = step * 3 % 17 + 1)
      h.update(s.data() + p, std::min(step, n - p));
    EXPECT_EQ(h.hex(), want) << n << " in pieces";
  }
  EXPECT_THROW(sha256_file(dir + "/absent"), tmo::Error);
}

const PromptDefaults kD{210, 0, 0};

std::string error_of(const std::string& text, const PromptDefaults& d = kD) {
  try {
    parse_prompts(text, "p.jsonl", d);
  } catch (const tmo::Error& e) {
    return e.what();
  }
  return "(no error)";
}

TEST(Prompts, ParsesLinesDefaultsAndOverrides) {
  const std::string text =
      "\xEF\xBB\xBF{\"id\": \"a\", \"text\": \"two people hug\"}\r\n"
      "\n   \n"
      "{\"text\": \"one walks away\", \"id\": \"b-2\", \"frames\": 40, \"samples\": 3}\n"
      "{\"id\": \"caf\xC3\xA9 1\", \"text\": \"x\", \"frames\": 1000}";
  std::vector<Prompt> p = parse_prompts(text, "p.jsonl", kD);
  ASSERT_EQ(p.size(), 3u);
  EXPECT_EQ(p[0].id, "a");
  EXPECT_EQ(p[0].text, "two people hug");
  EXPECT_EQ(p[0].frames, 210);
  EXPECT_EQ(p[0].samples, 1);
  EXPECT_EQ(p[0].line, 1);
  EXPECT_EQ(p[1].id, "b-2");
  EXPECT_EQ(p[1].frames, 40);
  EXPECT_EQ(p[1].samples, 3);
  EXPECT_EQ(p[1].line, 4);
  EXPECT_EQ(p[2].id, "caf\xC3\xA9 1");
  EXPECT_EQ(p[2].line, 5);
  EXPECT_EQ(total_items(p), 5);
  std::vector<Prompt> o = parse_prompts(text, "p.jsonl", {210, 17, 2});
  for (const Prompt& q : o) {
    EXPECT_EQ(q.frames, 17);
    EXPECT_EQ(q.samples, 2);
  }
}

TEST(Prompts, EveryProblemIsNamedWithItsLine) {
  const std::string ok = "{\"id\": \"a\", \"text\": \"t\"}\n";
  struct Case {
    std::string text, want;  // want: regex on the message
  };
  const std::vector<Case> cases = {
      {ok + "{\"id\": \"c\", \"text\": \"t\"}\n{\"id\": \"b\", \"text\": }\n",
       "^p\\.jsonl line 3: not valid JSON \\(column"},
      {ok + "[1, 2]\n", "line 2: expected a JSON object"},
      {ok + "\"a\"\n", "line 2: expected a JSON object"},
      {"{\"id\": \"a\", \"text\": \"t\", \"frame\": 3}", "line 1: unknown key \"frame\""},
      {"{\"text\": \"t\"}", "line 1: \"id\" \\(a string\\) is missing"},
      {"{\"id\": 3, \"text\": \"t\"}", "line 1: \"id\" \\(a string\\) is missing"},
      {"{\"id\": \"a\"}", "line 1: \"text\" \\(a string\\) is missing"},
      {"{\"id\": \"a/b\", \"text\": \"t\"}", "line 1: id \"a/b\" is not a safe folder name"},
      {"{\"id\": \"..\", \"text\": \"t\"}", "id \"\\.\\.\" is not a safe folder name"},
      {"{\"id\": \".\", \"text\": \"t\"}", "not a safe folder name"},
      {"{\"id\": \".hidden\", \"text\": \"t\"}", "starts with '\\.'"},
      {"{\"id\": \"a\\\\b\", \"text\": \"t\"}", "path separator"},
      {"{\"id\": \"a\\nb\", \"text\": \"t\"}", "id \"a\\\\nb\" .*control character"},
      {"{\"id\": \"a\\u007fb\", \"text\": \"t\"}", "control character"},
      {"{\"id\": \"\", \"text\": \"t\"}", "it is empty"},
      {"{\"id\": \" a\", \"text\": \"t\"}", "space"},
      {"{\"id\": \"job.json\", \"text\": \"t\"}", "\\.json or \\.jsonl"},
      {"{\"id\": \"manifest.0-of-1.jsonl\", \"text\": \"t\"}", "\\.json or \\.jsonl"},
      {"{\"id\": \"a.tmp.1\", \"text\": \"t\"}", "\\.tmp"},
      {"{\"id\": \"" + std::string(101, 'x') + "\", \"text\": \"t\"}", "longer than 100 bytes"},
      {ok + "{\"id\": \"b\", \"text\": \"\"}", "line 2: the text is empty"},
      {"{\"id\": \"b\", \"text\": \" \\t\\n \"}", "line 1: the text is empty"},
      {"{\"id\": \"b\", \"text\": \"a\\u0000b\"}", "the text contains NUL"},
      {"{\"id\": \"b\", \"text\": \"" + std::string(4097, 'x') + "\"}", "longer than 4096"},
      {"{\"id\": \"a\", \"text\": \"t\", \"frames\": 0}", "line 1: \"frames\" 0 is out of range"},
      {"{\"id\": \"a\", \"text\": \"t\", \"frames\": 1001}", "\"frames\" 1001 is out of range"},
      {"{\"id\": \"a\", \"text\": \"t\", \"frames\": -3}", "\"frames\" -3 is out of range"},
      {"{\"id\": \"a\", \"text\": \"t\", \"frames\": 18446744073709551615}", "out of range"},
      {"{\"id\": \"a\", \"text\": \"t\", \"frames\": 99999999999999999999999}",
       "\"frames\" must be an integer"},
      {"{\"id\": \"a\", \"text\": \"t\", \"frames\": 20.5}", "\"frames\" must be an integer"},
      {"{\"id\": \"a\", \"text\": \"t\", \"frames\": \"20\"}", "\"frames\" must be an integer"},
      {"{\"id\": \"a\", \"text\": \"t\", \"samples\": 0}", "\"samples\" 0 is out of range"},
      {"{\"id\": \"a\", \"text\": \"t\", \"samples\": 100001}", "out of range"},
      {ok + ok, "line 2: duplicate id \"a\" \\(first on line 1\\)"},
      {ok + "{\"id\": \"A\", \"text\": \"t\"}", "line 2: id \"A\" differs only in letter case"},
      {ok + std::string(65537, ' ') + "\n", "line 2: longer than 65536 bytes"},
      {"", "^p\\.jsonl: no prompts"},
      {"\n \n", "no prompts"},
      {"{\"id\": \"a\", \"text\": \"\xff\"}", "not valid JSON"},
      {std::string(30000, '[') + std::string(30000, ']'), "line 1: expected a JSON object"},
      {"{\"id\": \"a\", \"text\": \"t\", \"samples\": 100000}\n"
       "{\"id\": \"b\", \"text\": \"t\", \"samples\": 100000}\n",
       "(no error)"},
  };
  for (const Case& c : cases) {
    const std::string e = error_of(c.text);
    EXPECT_TRUE(std::regex_search(e, std::regex(c.want)))
        << "got: " << e << "\nwant: " << c.want << "\ninput: " << c.text.substr(0, 200);
    EXPECT_EQ(e.find('\n'), std::string::npos) << e;
  }
  // the job's bound on samples
  std::string many;
  for (int i = 0; i < 101; ++i)
    many += "{\"id\": \"p" + std::to_string(i) + "\", \"text\": \"t\", \"samples\": 100000}\n";
  EXPECT_TRUE(std::regex_search(error_of(many), std::regex("line 101: the job exceeds")))
      << error_of(many);
  // the line-count bound (empty lines count: they are read)
  EXPECT_TRUE(std::regex_search(error_of(ok + std::string(kMaxLines, '\n')),
                                std::regex("more than 1000000 lines")));
}

// Random bytes and random edits of a good file: the reader only ever throws tmo::Error.
TEST(Prompts, RandomInputOnlyThrowsItsError) {
  const std::string good =
      "{\"id\": \"a\", \"text\": \"two people\", \"frames\": 30, \"samples\": 2}\n"
      "{\"id\": \"b\", \"text\": \"hug\"}\n";
  std::mt19937 g(11);
  int parsed = 0;
  for (int i = 0; i < 3000; ++i) {
    std::string s = good;
    if (i % 3 == 0) {
      s.assign(size_t(g() % 200), '\0');
      for (char& c : s) c = char(g());
    } else {
      for (int e = 0, n = int(g() % 4) + 1; e < n; ++e) s[g() % s.size()] = char(g());
    }
    try {
      parse_prompts(s, "r", kD);
      ++parsed;
    } catch (const tmo::Error&) {
    }
  }
  EXPECT_GT(parsed, 0);
}

TEST(Prompts, FileBounds) {
  const std::string dir = tmo::test::temp_dir();
  EXPECT_THROW(read_prompts(dir + "/absent.jsonl", kD), tmo::Error);
  EXPECT_THROW(read_prompts(dir, kD), tmo::Error);  // a folder
  {
    std::ofstream f(dir + "/big.jsonl", std::ios::binary);
    f.seekp(kMaxFileBytes);
    f.put('\n');
  }
  try {
    read_prompts(dir + "/big.jsonl", kD);
    ADD_FAILURE() << "no error";
  } catch (const tmo::Error& e) {
    EXPECT_NE(std::string(e.what()).find("larger than 64 MiB"), std::string::npos) << e.what();
  }
  std::ofstream(dir + "/ok.jsonl") << "{\"id\": \"a\", \"text\": \"t\"}\n";
  EXPECT_EQ(read_prompts(dir + "/ok.jsonl", kD).size(), 1u);
}

// The seed formula of batch_job.h, written out again from its documentation.
uint64_t doc_seed(uint64_t S, const std::string& id, uint64_t k) {
  auto mix = [](uint64_t z) {
    z += 0x9e3779b97f4a7c15ull;
    z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ull;
    z = (z ^ (z >> 27)) * 0x94d049bb133111ebull;
    return z ^ (z >> 31);
  };
  uint64_t h = 14695981039346656037ull;  // FNV-1a 64 offset basis
  for (unsigned char c : id) h = (h ^ c) * 1099511628211ull;
  return mix(mix(mix(S) ^ h) ^ k);
}

TEST(Seeds, FollowTheDocumentedDerivation) {
  // FNV-1a 64 published vectors (Fowler/Noll/Vo test suite)
  EXPECT_EQ(fnv1a64(""), 0xcbf29ce484222325ull);
  EXPECT_EQ(fnv1a64("a"), 0xaf63dc4c8601ec8cull);
  EXPECT_EQ(fnv1a64("foobar"), 0x85944171f73967e8ull);
  std::set<uint64_t> all;
  for (uint64_t S : {0ull, 1ull, 12345ull, ~0ull})
    for (const char* id : {"a", "b", "a0", "walk-07", "caf\xC3\xA9"})
      for (int64_t k : {0, 1, 2, 99}) {
        EXPECT_EQ(sample_seed(S, id, k), doc_seed(S, id, uint64_t(k))) << S << id << k;
        all.insert(sample_seed(S, id, k));
      }
  EXPECT_EQ(all.size(), 4u * 5u * 4u);  // no two alike
}

TEST(Shards, ParseAndEnvironment) {
  Shard s = parse_shard("2/5");
  EXPECT_EQ(s.i, 2);
  EXPECT_EQ(s.n, 5);
  EXPECT_EQ(s.name(), "2-of-5");
  for (const char* bad :
       {"", "1", "/", "1/", "/2", "2/2", "3/2", "-1/2", "1/0", "a/b", "1/2/3", "0/100001", " 1/2"})
    EXPECT_THROW(parse_shard(bad), tmo::Error) << bad;
  auto env = [](std::map<std::string, std::string> m) {
    return [m](const char* n) -> const char* {
      auto it = m.find(n);
      return it == m.end() ? nullptr : it->second.c_str();
    };
  };
  Shard e;
  EXPECT_FALSE(shard_from_env(env({}), e));
  ASSERT_TRUE(shard_from_env(env({{"SLURM_ARRAY_TASK_ID", "7"},
                                  {"SLURM_ARRAY_TASK_MIN", "5"},
                                  {"SLURM_ARRAY_TASK_COUNT", "3"}}),
                             e));
  EXPECT_EQ(e.i, 2);
  EXPECT_EQ(e.n, 3);
  EXPECT_THROW(shard_from_env(env({{"SLURM_ARRAY_TASK_ID", "1"}}), e), tmo::Error);
  EXPECT_THROW(shard_from_env(env({{"SLURM_ARRAY_TASK_ID", "x"},
                                   {"SLURM_ARRAY_TASK_MIN", "0"},
                                   {"SLURM_ARRAY_TASK_COUNT", "3"}}),
                              e),
               tmo::Error);
  // --array=0-10:5 is tasks 0, 5, 10 (COUNT 3): task 5 is no shard of 3
  EXPECT_THROW(shard_from_env(env({{"SLURM_ARRAY_TASK_ID", "5"},
                                   {"SLURM_ARRAY_TASK_MIN", "0"},
                                   {"SLURM_ARRAY_TASK_COUNT", "3"}}),
                              e),
               tmo::Error);
}

TEST(Shards, PartitionTheItems) {
  std::vector<Prompt> p = parse_prompts(
      "{\"id\": \"a\", \"text\": \"t\", \"samples\": 3}\n{\"id\": \"b\", \"text\": \"t\"}\n"
      "{\"id\": \"c\", \"text\": \"t\", \"samples\": 4}\n",
      "p", kD);
  const int64_t N = total_items(p);
  ASSERT_EQ(N, 8);
  for (int64_t n = 1; n <= 10; ++n) {
    std::vector<int> seen(size_t(N), 0);
    for (int64_t i = 0; i < n; ++i) {
      Shard s;
      s.i = i;
      s.n = n;
      for (const Item& it : shard_items(p, s)) {
        EXPECT_EQ(it.index % n, i);
        ++seen[size_t(it.index)];
        // index j numbers (prompt, k) prompt by prompt
        int64_t j = it.k;
        for (int64_t q = 0; q < it.prompt; ++q) j += p[size_t(q)].samples;
        EXPECT_EQ(j, it.index);
      }
    }
    for (int c : seen) EXPECT_EQ(c, 1) << "n = " << n;
  }
}

Job small_job() {
  Job j;
  j.prompts = parse_prompts(
      "{\"id\": \"a\", \"text\": \"two \\\"people\\\"\", \"frames\": 20, \"samples\": 2}\n"
      "{\"id\": \"b\", \"text\": \"t\"}\n",
      "p", kD);
  j.shards = 3;
  j.seed = 18446744073709551615ull;
  j.sampling.steps = 10;
  j.sampling.cfg = 2.25;
  j.formats = {"npy", "joints"};
  j.model = "tiny-transformer, 123 bytes";
  return j;
}

TEST(Job, RoundTripAndDifferences) {
  const Job j = small_job();
  const Job r = parse_job(job_json(j), "job.json");
  EXPECT_EQ(job_difference(r, j), "");
  EXPECT_EQ(r.seed, j.seed);
  EXPECT_EQ(r.prompts[0].text, "two \"people\"");
  auto changed = [&](auto edit, const char* want) {
    Job k = j;
    edit(k);
    const std::string d = job_difference(j, k);
    EXPECT_TRUE(std::regex_search(d, std::regex(want))) << d << " / " << want;
  };
  changed([](Job& k) { k.shards = 1; }, "started as 3 shards .* pass --shard i/3");
  changed([](Job& k) { k.seed = 1; }, "--seed 18446744073709551615 and this run has 1");
  changed([](Job& k) { k.sampling.steps = 50; }, "--steps 10 and this run has 50");
  changed([](Job& k) { k.sampling.cfg = 3.5; }, "--cfg 2.25 and this run has 3.5");
  changed([](Job& k) { k.sampling.precision = "bf16"; }, "--precision fp32");
  changed([](Job& k) { k.formats = {"npy"}; }, "--formats npy,joints and this run has npy");
  changed([](Job& k) { k.foot_lock = true; }, "--foot-lock off and this run has on");
  changed([](Job& k) { k.template_lengths = true; }, "--template-lengths off");
  {
    Job k = j;
    k.formats = {"npy", "bvh", "smpl"};
    k.template_lengths = true;
    const Job back = parse_job(job_json(k), "job.json");
    EXPECT_EQ(job_difference(back, k), "");
    // a job file of the first version, without the exporters' options, reads as both off
    std::string old = job_json(j);
    const std::string tail = ",\"foot_lock\":false,\"template_lengths\":false";
    ASSERT_NE(old.find(tail), std::string::npos);
    old.replace(old.find(tail), tail.size(), "");
    EXPECT_EQ(job_difference(parse_job(old, "job.json"), j), "") << old;
    // formats out of their order, twice, or unknown
    for (const char* f : {"[\"bvh\",\"npy\"]", "[\"npy\",\"npy\"]", "[\"gif\"]", "[]"}) {
      std::string bad = job_json(k);
      const std::string list = "[\"npy\",\"bvh\",\"smpl\"]";
      bad.replace(bad.find(list), list.size(), f);
      EXPECT_THROW(parse_job(bad, "job.json"), tmo::Error) << bad;
    }
  }
  changed([](Job& k) { k.model = "x"; }, "another model");
  changed([](Job& k) { k.prompts[1].text = "u"; }, "prompt 2 differs");
  changed([](Job& k) { k.prompts.pop_back(); }, "holds 2 prompts and this run has 1");
  for (const char* bad : {"", "{}", "[]", "{\"format\": \"timotion-batch-job\", \"version\": 2}"})
    EXPECT_THROW(parse_job(bad, "job.json"), tmo::Error) << bad;
  std::string unsafe = job_json(j);
  unsafe.replace(unsafe.find("\"id\":\"a\""), 8, "\"id\":\"..\"");
  EXPECT_THROW(parse_job(unsafe, "job.json"), tmo::Error);
}

TEST(Manifest, RecordsRoundTripAndTornLines) {
  const Job j = small_job();
  Job all = j;
  all.formats = output_formats();
  std::vector<std::string> paths;
  for (const OutFile& f : expected_record(all, j.prompts[1], 12).files) paths.push_back(f.path);
  EXPECT_EQ(paths, (std::vector<std::string>{"b/12.npy", "b/12.joints.npy", "b/12.p1.bvh",
                                             "b/12.p2.bvh", "b/12.p1.npz", "b/12.p2.npz"}));
  EXPECT_THROW(output_names(0, "gif"), tmo::Error);
  Record r = expected_record(j, j.prompts[0], 1);
  EXPECT_EQ(r.seed, sample_seed(j.seed, "a", 1));
  ASSERT_EQ(r.files.size(), 2u);
  EXPECT_EQ(r.files[0].path, "a/1.npy");
  EXPECT_EQ(r.files[1].path, "a/1.joints.npy");
  r.files[0].sha256 = sha("x");
  r.files[1].sha256 = sha("y");
  r.seconds = 1.25;
  const std::string line = record_json(r);
  EXPECT_EQ(line.find('\n'), std::string::npos);
  Record back = parse_record(line, "m");
  EXPECT_TRUE(same_sample(back, r));
  EXPECT_EQ(back.seed, r.seed);  // all 64 bits (a string, not a double)
  EXPECT_EQ(back.files[1].sha256, r.files[1].sha256);
  EXPECT_EQ(record_json(back), line);
  Record other = back;
  other.sampling.steps = 11;
  EXPECT_FALSE(same_sample(other, r));

  ManifestText m = parse_manifest(line + "\n" + line + "\n" + line.substr(0, 40), "m");
  EXPECT_EQ(m.records.size(), 2u);
  EXPECT_TRUE(m.torn);
  EXPECT_EQ(m.good_bytes, int64_t(2 * (line.size() + 1)));
  EXPECT_FALSE(parse_manifest(line + "\n", "m").torn);
  try {
    parse_manifest(line + "\n" + line.substr(0, 40) + "\n" + line + "\n", "m");
    ADD_FAILURE() << "a cut line inside the file must be an error";
  } catch (const tmo::Error& e) {
    EXPECT_NE(std::string(e.what()).find("m line 2: not a manifest record"), std::string::npos)
        << e.what();
  }
  std::string bad_sha = line;
  bad_sha.replace(bad_sha.find(sha("x")), 64, std::string(64, 'g'));
  EXPECT_THROW(parse_record(bad_sha, "m"), tmo::Error);
}

std::string slurp(const std::string& p) {
  std::ifstream f(p, std::ios::binary);
  return std::string(std::istreambuf_iterator<char>(f), {});
}

TEST(Manifest, WriterLocksAppendsTruncatesRewrites) {
  const std::string dir = tmo::test::temp_dir(), p = dir + "/manifest.0-of-1.jsonl";
  {
    ManifestWriter w(p);
    EXPECT_THROW(ManifestWriter second(p), tmo::Error);  // the same shard twice
    w.append("one");
    w.append("two");
    EXPECT_EQ(slurp(p), "one\ntwo\n");
    {
      std::ofstream f(p, std::ios::app);
      f << "thr";  // a cut-off append
    }
    w.truncate(8);
    EXPECT_EQ(slurp(p), "one\ntwo\n");
    w.rewrite({"two"});
    w.append("three");
    EXPECT_EQ(slurp(p), "two\nthree\n");
  }
  ManifestWriter again(p);  // the lock went with the first writer
  again.append("four");
  EXPECT_EQ(slurp(p), "two\nthree\nfour\n");
}

TEST(Manifest, TemporariesOfTheGivenSamplesOnly) {
  const std::string dir = tmo::test::temp_dir();
  for (const char* n : {"1.npy.tmp.77", "1.joints.npy.tmp.5", "10.npy.tmp.77", "2.npy.tmp.1",
                        "1.npy", "x1.npy.tmp.3"})
    std::ofstream(dir + "/" + n) << "x";
  EXPECT_EQ(remove_temporaries(dir, {1, 3}), 2);
  std::set<std::string> left;
  for (auto& e : fs::directory_iterator(dir)) left.insert(e.path().filename().string());
  EXPECT_EQ(left, (std::set<std::string>{"10.npy.tmp.77", "2.npy.tmp.1", "1.npy", "x1.npy.tmp.3"}));
  EXPECT_EQ(remove_temporaries(dir + "/absent", {1}), 0);
}

TEST(Manifest, JobFileIsCreatedOnce) {
  const std::string dir = tmo::test::temp_dir(), p = dir + "/job.json";
  std::ofstream(dir + "/job.json.tmp.s0.123") << "left by a crash";
  EXPECT_EQ(create_or_read_job(p, "first\n", "s0"), "first\n");
  EXPECT_EQ(create_or_read_job(p, "second\n", "s1"), "first\n");
  EXPECT_EQ(slurp(p), "first\n");
  int files = 0;
  for (auto& e : fs::directory_iterator(dir)) files += e.is_regular_file();
  EXPECT_EQ(files, 1);  // no temporary left
  EXPECT_TRUE(file_matches(p, sha("first\n")));
  EXPECT_FALSE(file_matches(p, sha("second\n")));
  EXPECT_FALSE(file_matches(dir + "/absent", sha("")));
  std::ofstream(dir + "/m.jsonl.tmp.77") << "left by a crash";
  write_text_durable(dir + "/m.jsonl", "merged\n");
  EXPECT_EQ(slurp(dir + "/m.jsonl"), "merged\n");
  files = 0;
  for (auto& e : fs::directory_iterator(dir)) files += e.is_regular_file();
  EXPECT_EQ(files, 2);  // job.json and m.jsonl
}

}  // namespace
