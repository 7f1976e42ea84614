// `timotion batch`: what it keeps in the output folder D besides the samples —
//   D/job.json                 the job (prompts and every setting that changes the bytes, and
//                              the shard count); written once, and every later run or shard on
//                              D must describe the same job
//   D/manifest.<i>-of-<n>.jsonl one line per finished sample of shard i, appended durably
//   D/manifest.jsonl           the merged manifest (`batch --merge D`), in job order
// and the file operations they need (durable appends, checksums, leftover temporary files).
#pragma once
#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

#include "tools/cli/batch_job.h"

namespace tmo::cli::batch {

constexpr int64_t kMaxManifestLineBytes = 65536;
constexpr int64_t kMaxManifestBytes = 4ll << 30;

struct OutFile {
  std::string path;    // relative to D: "<id>/<k>.npy"
  std::string sha256;  // 64 lowercase hex digits
};

// One finished sample: one manifest line.
struct Record {
  std::string id, text;
  int64_t k = 0;
  uint64_t seed = 0;  // written as a decimal string: a uint64 does not survive a double
  int64_t frames = 0;
  Sampling sampling;
  std::vector<OutFile> files;
  double seconds = 0;  // wall time of its network batch divided by the samples in it
};

// The line (without '\n'): {"id","k","seed","frames","text","sampler","steps","cfg",
// "precision","files":[{"path","sha256"}...],"seconds"}.
std::string record_json(const Record& r);
// Parses one line; throws tmo::Error "<where>: ..." when it is not such a record.
Record parse_record(std::string_view line, const std::string& where);

// The record sample k of prompt p of the job must have (files without checksums, seconds 0).
Record expected_record(const Job& job, const Prompt& p, int64_t k);
// Everything but the checksums and the time agrees.
bool same_sample(const Record& got, const Record& want);

struct ManifestText {
  std::vector<Record> records;
  std::vector<int64_t> line_of;  // 1-based line number of each record
  int64_t good_bytes = 0;        // bytes up to and including the last '\n'
  bool torn = false;             // a last line without '\n' (a run cut off mid-append): ignored
};
// Every complete line must be a record (else tmo::Error "<name> line N: ..."); an incomplete
// last line is reported as torn and not parsed.
ManifestText parse_manifest(std::string_view text, const std::string& name);
// The same from a file (an absent file is empty), bounded by kMaxManifestBytes.
ManifestText read_manifest(const std::string& path);

// The manifest of one shard, opened for appending and locked (flock) so that a second process
// of the same shard on the same folder fails at once instead of interleaving lines.
class ManifestWriter {
 public:
  explicit ManifestWriter(const std::string& path);
  ~ManifestWriter();
  ManifestWriter(const ManifestWriter&) = delete;
  ManifestWriter& operator=(const ManifestWriter&) = delete;
  // Keeps the first `bytes` bytes (drops a torn last line), durably.
  void truncate(int64_t bytes);
  // Replaces the contents with these lines (each without '\n'), durably.
  void rewrite(const std::vector<std::string>& lines);
  // Appends line + '\n' with one write() and fsyncs it: after a crash the line is either
  // complete or a torn last line that the next run drops.
  void append(const std::string& line);
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  int fd_ = -1;
};

// fsync of a file (by path) and of a folder: what makes a rename or a new file durable.
void fsync_path(const std::string& path);
// Does `path` hold bytes with this sha256? (false when it cannot be read)
bool file_matches(const std::string& path, const std::string& sha256);
// Removes leftover temporary files "<k>.<...>.tmp<...>" of the given sample numbers k from
// folder dir (what a run killed while writing leaves). Returns how many it removed.
int64_t remove_temporaries(const std::string& dir, const std::vector<int64_t>& ks);

// Creates D/job.json with `text` if it does not exist (atomically: a temporary file linked
// into place, so of several shards starting together exactly one creates it); otherwise
// returns the existing file's text (bounded) for the caller to compare. Temporary files of
// this tag that a crash left are removed.
std::string create_or_read_job(const std::string& path, const std::string& text,
                               const std::string& tmp_tag);
// Writes `text` to path atomically and durably (temporary file, fsync, rename, fsync folder),
// removing temporary files of path that a crashed earlier write left.
void write_text_durable(const std::string& path, const std::string& text);

}  // namespace tmo::cli::batch
