// The CLI's failure contract (../shared/spec/interface.md): every failure prints ONE clear line
// to stderr and exits 1 (2 for bad usage: the command line itself); no crash, no hang (each run
// under `timeout`), no output file left behind and no existing file changed, no raw control
// character on the terminal. One table row per way to get it wrong, all run on one tiny
// synthetic model; a row may prepare its folder {C} first (a FIFO, a symbolic link, a copy of
// the model) with shell commands.
#include <sys/stat.h>
#include <unistd.h>

#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <random>
#include <sstream>

#include "graph/npy.h"
#include "graph/safetensors.h"
#include "support/cli_failure.h"
#include "support/support.h"

namespace fs = std::filesystem;
using tmo::test::run;
using tmo::test::shell_quote;

namespace {

// The folder of shared inputs: a tiny model and the broken files the cases feed it.
struct Inputs {
  std::string dir, model;
};

void write_bytes(const std::string& path, const std::vector<uint8_t>& b) {
  FILE* f = std::fopen(path.c_str(), "wb");
  ASSERT_NE(f, nullptr) << path;
  ASSERT_EQ(std::fwrite(b.data(), 1, b.size(), f), b.size());
  std::fclose(f);
}

using tmo::test::randn;

// Makes the shared inputs in `dir`.
void make_inputs(const std::string& dir) {
  {
    Inputs r;
    r.dir = dir;
    r.model = r.dir + "/m.safetensors";
    auto res = run(shell_quote(tmo::test::timotion_exe()) +
                   " make-model --preset tiny-transformer --seed 1 --out " + shell_quote(r.model));
    EXPECT_EQ(res.code, 0) << res.err;
    const std::string& d = r.dir;
    std::vector<uint8_t> bytes = tmo::read_file(r.model);
    write_bytes(d + "/head.safetensors", {bytes.begin(), bytes.begin() + 3000});  // cut in header
    write_bytes(d + "/half.safetensors",
                {bytes.begin(), bytes.begin() + std::ptrdiff_t(bytes.size() / 2)});  // in data
    std::vector<uint8_t> junk(5000);
    std::mt19937 g(7);
    for (auto& b : junk) b = uint8_t(g());
    write_bytes(d + "/junk.bin", junk);
    fs::create_directories(d + "/modeldir");
    tmo::write_npy(d + "/noise.npy", randn(20 * 524, 1).data(), {1, 20, 524});
    tmo::write_npy(d + "/noise_w.npy", randn(20 * 100, 2).data(), {1, 20, 100});
    tmo::write_npy(d + "/noise_b2.npy", randn(2 * 20 * 524, 3).data(), {2, 20, 524});
    std::vector<float> v = randn(20 * 524, 4);
    v[1576] = std::numeric_limits<float>::quiet_NaN();
    tmo::write_npy(d + "/noise_nan.npy", v.data(), {1, 20, 524});
    v[1576] = std::numeric_limits<float>::infinity();
    tmo::write_npy(d + "/noise_inf.npy", v.data(), {1, 20, 524});
    std::vector<int32_t> iv(20 * 524, 1);
    tmo::write_npy_i32(d + "/noise_i32.npy", iv.data(), {1, 20, 524});
    tmo::write_npy(d + "/cond.npy", randn(768, 5).data(), {1, 768});
    tmo::write_npy(d + "/cond_w.npy", randn(100, 6).data(), {1, 100});
    int32_t t = 500, tt[2] = {1, 2};
    tmo::write_npy_i32(d + "/t.npy", &t, {1});
    tmo::write_npy_i32(d + "/t2.npy", tt, {1, 2});
    tmo::write_npy(d + "/gt.npy", randn(20 * 2 * 262, 8).data(), {20, 2, 262});
    tmo::write_npy(d + "/gt_w.npy", randn(20 * 262, 9).data(), {20, 262});
    tmo::write_npy(d + "/x1001.npy", randn(1001 * 524, 10).data(), {1, 1001, 524});
    tmo::write_npy(d + "/cond257.npy", randn(257 * 768, 11).data(), {257, 768});
    std::vector<float> sd(262, 1.f);
    sd[5] = 0;
    tmo::write_npy(d + "/std0.npy", sd.data(), {262});
    // .npy headers NumPy reads differently: a repeated 'shape' (Python keeps the last), and a
    // descr with no closing quote.
    auto npy_text = [&](const std::string& name, std::string h, size_t data) {
      while ((10 + h.size() + 1) % 64) h += ' ';
      h += '\n';
      std::vector<uint8_t> b = {0x93, 'N', 'U', 'M', 'P', 'Y', 1, 0, uint8_t(h.size()), 0};
      b.insert(b.end(), h.begin(), h.end());
      b.resize(b.size() + data);
      write_bytes(d + "/" + name, b);
    };
    npy_text("dup_shape.npy",
             "{'descr': '<f4', 'fortran_order': False, 'shape': (1, 20, 524), 'shape': (1, 2, "
             "524), }",
             20 * 524 * 4);
    npy_text("long_noise.npy",
             "{'descr': '<f4', 'fortran_order': False, 'shape': (1, 100000, 524), }", 0);
    npy_text("short_noise.npy", "{'descr': '<f4', 'fortran_order': False, 'shape': (1, 20, 524), }",
             1000);
    int32_t t1000 = 1000;
    tmo::write_npy_i32(d + "/t1000.npy", &t1000, {1});
    tmo::write_npy(d + "/gt_b2.npy", randn(2 * 20 * 2 * 262, 12).data(), {2, 20, 2, 262});
    // Models with one bad value: a NaN weight, a zero in normalizer.std.
    {
      tmo::st::Header h = tmo::st::parse(bytes.data(), bytes.size(), "m");
      auto poke = [&](const char* tensor, size_t index, float v, const std::string& name) {
        std::vector<uint8_t> b = bytes;
        const tmo::st::TensorInfo* t = h.find(tensor);
        ASSERT_NE(t, nullptr) << tensor;
        std::memcpy(b.data() + h.data_offset + t->begin + 4 * index, &v, 4);
        write_bytes(d + "/" + name, b);
      };
      poke("decoder.net.blocks.1.ffn.linear1.weight", 7, std::numeric_limits<float>::quiet_NaN(),
           "nan_weight.safetensors");
      poke("normalizer.std", 3, 0.f, "zero_std.safetensors");
    }
    ASSERT_EQ(
        run("head -c 100000000 /dev/zero | gzip -1 > " + shell_quote(d + "/bomb.txt.gz")).code, 0);
    npy_text("bad_descr.npy", "{'descr': '<f4, 'fortran_order': False, 'shape': (1, 20, 524), }",
             20 * 524 * 4);
    FILE* f = std::fopen((d + "/locked.safetensors").c_str(), "wb");
    if (f) std::fclose(f);
    fs::permissions(d + "/locked.safetensors", fs::perms::none);
  }
}

// The inputs are made once per build of timotion and shared by the processes ctest starts (one
// per case): `stamp` names the executable they were made with.
const Inputs& inputs() {
  static Inputs in = [] {
    struct stat st {};
    ::stat(tmo::test::timotion_exe().c_str(), &st);
    const std::string key = std::to_string(st.st_mtim.tv_sec) + "." +
                            std::to_string(st.st_mtim.tv_nsec) + "." + std::to_string(st.st_size);
    const std::string dir = tmo::test::bin_dir() + "/../tmp/cli_errors_inputs";
    auto current = [&] {
      std::ifstream f(dir + "/stamp");
      std::string k;
      return std::getline(f, k) && k == key;
    };
    if (!current()) {
      std::string t = tmo::test::temp_dir();
      make_inputs(t);
      std::ofstream(t + "/stamp") << key << "\n";
      if (!current()) {  // nobody else made them meanwhile: put ours in place
        std::error_code ec;
        const std::string old = dir + ".old." + std::to_string(::getpid());
        fs::rename(dir, old, ec);
        fs::rename(t, dir, ec);
        fs::remove_all(old, ec);
      }
    }
    return Inputs{dir, dir + "/m.safetensors"};
  }();
  return in;
}

struct Case {
  Case(const char* n, std::string a, int c, const char* m, bool nr = false, std::string su = "")
      : name(n),
        args(std::move(a)),
        code(c),
        message(m),
        needs_non_root(nr),
        setup(std::move(su)) {}
  const char* name;
  std::string args;  // {M} model, {D} inputs folder, {C} this case's (initially empty) folder
  int code;
  const char* message;  // regex the one stderr line must match (search)
  bool needs_non_root;
  std::string setup;  // shell commands run first in the same shell (e.g. mkfifo {C}/f)
};

const std::string kGen0 = "generate --text 'two people shake hands' --steps 10 ";
const std::string kGen = kGen0 + "--model {M} ";
const std::string kOut = " --out {C}/out.npy";

std::string many_texts(int n) {
  std::string s;
  for (int i = 0; i < n; ++i) s += " --text p" + std::to_string(i);
  return s;
}

std::vector<Case> cases() {
  const std::string g = kGen + "--frames 20";
  return {
      // the model file
      {"missing_model", kGen0 + "--model {D}/nope.safetensors" + kOut, 1,
       "nope\\.safetensors: cannot open.*No such file"},
      {"model_is_folder", kGen0 + "--model {D}/modeldir" + kOut, 1, "modeldir: not a regular file"},
      {"model_unreadable", kGen0 + "--model {D}/locked.safetensors" + kOut, 1,
       "locked\\.safetensors: cannot open.*Permission denied", true},
      {"model_random_bytes", kGen0 + "--model {D}/junk.bin" + kOut, 1,
       "junk\\.bin: not a timotion model file"},
      {"model_is_npy", kGen0 + "--model {D}/noise.npy" + kOut, 1,
       "noise\\.npy: is a \\.npy array, not a model file"},
      {"model_truncated_header", kGen0 + "--model {D}/head.safetensors" + kOut, 1,
       "head\\.safetensors: not a timotion model file \\(header length"},
      {"model_truncated_data", kGen0 + "--model {D}/half.safetensors" + kOut, 1,
       "half\\.safetensors: not a timotion model file"},
      // --noise
      {"noise_shape", g + " --noise {D}/noise_w.npy" + kOut, 1,
       "--noise .*noise_w\\.npy: shape \\(1, 20, 100\\), expected \\(\\*, \\*, 524\\)"},
      {"noise_nan", kGen + "--noise {D}/noise_nan.npy" + kOut, 1,
       "--noise .*: value 1576 is not finite \\(nan\\)"},
      {"noise_inf", kGen + "--noise {D}/noise_inf.npy" + kOut, 1,
       "--noise .*: value 1576 is not finite \\(inf\\)"},
      {"noise_int32", kGen + "--noise {D}/noise_i32.npy" + kOut, 1,
       "--noise .*: expected float32 values, got integers"},
      {"noise_batch", kGen + "--noise {D}/noise_b2.npy" + kOut, 1,
       "--noise .* has 2 motions but there are 1 prompts"},
      {"noise_frames_mismatch", kGen + "--frames 30 --noise {D}/noise.npy" + kOut, 1,
       "--noise has 20 frames, --frames says 30"},
      {"noise_missing_file", kGen + "--noise {D}/absent.npy" + kOut, 1, "absent\\.npy"},
      {"noise_is_folder", kGen + "--noise {D}/modeldir" + kOut, 1,
       "--noise .*modeldir: not a regular file \\(a folder\\)"},
      {"noise_dup_shape", kGen + "--noise {D}/dup_shape.npy" + kOut, 1,
       "dup_shape\\.npy: malformed \\.npy header: key 'shape' appears twice"},
      {"noise_bad_descr", kGen + "--noise {D}/bad_descr.npy" + kOut, 1,
       "bad_descr\\.npy: malformed \\.npy header"},
      {"cond_257_rows", "generate --model {M} --cond {D}/cond257.npy --frames 20" + kOut, 1,
       "--cond .*: shape \\(257, 768\\): axis 0 is at most 256"},
      // inputs that are not regular files: refused at once, never a blocking open
      {"model_fifo", kGen0 + "--model {C}/f" + kOut, 1, "f: not a regular file \\(a FIFO\\)", false,
       "mkfifo {C}/f"},
      {"noise_fifo", kGen + "--noise {C}/f" + kOut, 1, "f: not a regular file \\(a FIFO\\)", false,
       "mkfifo {C}/f"},
      {"cond_fifo", "generate --model {M} --cond {C}/f" + kOut, 1, "f: not a regular file", false,
       "mkfifo {C}/f"},
      {"denoise_x_fifo", "denoise --model {M} --x {C}/f --t {D}/t.npy --cond {D}/cond.npy" + kOut,
       1, "--x .*f: not a regular file \\(a FIFO\\)", false, "mkfifo {C}/f"},
      {"inspect_fifo", "inspect {C}/f", 1, "f: not a regular file \\(a FIFO\\)", false,
       "mkfifo {C}/f"},
      {"make_model_vocab_fifo",
       "make-model --preset tiny-transformer --vocab {C}/f --out {C}/m.safetensors", 1,
       "f: not a regular file \\(a FIFO\\)", false, "mkfifo {C}/f"},
      {"make_model_vocab_dev_zero",
       "make-model --preset tiny-transformer --vocab /dev/zero --out {C}/m.safetensors", 1,
       "/dev/zero: not a regular file \\(a character device\\)"},
      {"make_model_std_fifo",
       "make-model --preset tiny-transformer --std {C}/f --out {C}/m.safetensors", 1,
       "--std .*f: not a regular file", false, "mkfifo {C}/f"},
      // numbers
      // numbers (usage: exit 2)
      {"frames_0", kGen + "--frames 0" + kOut, 2, "--frames must be 1 to 1000, not 0"},
      {"frames_1001", kGen + "--frames 1001" + kOut, 2, "--frames must be 1 to 1000, not 1001"},
      {"frames_negative", kGen + "--frames -5" + kOut, 2, "--frames must be 1 to 1000, not -5"},
      {"frames_not_a_number", kGen + "--frames abc" + kOut, 2, "--frames.*abc"},
      {"steps_999", "generate --model {M} --text hi --frames 20 --steps 999" + kOut, 2,
       "--steps 999: no stride gives exactly.*the nearest counts that work are 500 and 1000"},
      {"steps_37", "generate --model {M} --text hi --frames 20 --steps 37" + kOut, 2,
       "--steps 37: .*the nearest counts that work are 36 and 38"},
      {"steps_64", "generate --model {M} --text hi --frames 20 --steps 64" + kOut, 2,
       "--steps 64: .*the nearest counts that work are 63 and 67"},
      {"steps_99", "generate --model {M} --text hi --frames 20 --steps 99" + kOut, 2,
       "--steps 99: .*the nearest counts that work are 91 and 100"},
      {"steps_1", "generate --model {M} --text hi --frames 20 --steps 1" + kOut, 2,
       "--steps 1: .*the nearest count that works is 2"},
      {"steps_0", "generate --model {M} --text hi --frames 20 --steps 0" + kOut, 2,
       "--steps 0: the ddim schedule takes 1 to 1000"},
      {"steps_negative", "generate --model {M} --text hi --frames 20 --steps -1" + kOut, 2,
       "--steps -1: the ddim schedule takes"},
      {"cfg_negative", g + " --cfg -1" + kOut, 2, "--cfg must be 0 to 100, not -1"},
      {"cfg_nan", g + " --cfg nan" + kOut, 2, "--cfg must be 0 to 100, not nan"},
      {"cfg_inf", g + " --cfg inf" + kOut, 2, "--cfg must be 0 to 100, not inf"},
      {"cfg_1e38", g + " --cfg 1e38" + kOut, 2, "--cfg must be 0 to 100, not 1e\\+38"},
      {"eta_negative", g + " --eta -0.5" + kOut, 2, "--eta must be 0 to 1, not -0.5"},
      {"eta_1e30", g + " --eta 1e30" + kOut, 2, "--eta must be 0 to 1, not 1e\\+30"},
      {"threads_negative", g + " --threads -1" + kOut, 2,
       "--threads must be 0 \\(all cores\\) to 4096, not -1"},
      {"threads_100000", g + " --threads 100000" + kOut, 2,
       "--threads must be 0 \\(all cores\\) to 4096, not 100000"},
      {"encode_threads_100000", "encode --model {M} --text hi --threads 100000" + kOut, 2,
       "--threads must be 0 \\(all cores\\) to 4096"},
      {"denoise_threads_100000",
       "denoise --model {M} --x {D}/noise.npy --t {D}/t.npy --cond {D}/cond.npy --threads 100000" +
           kOut,
       2, "--threads must be 0 \\(all cores\\) to 4096"},
      {"bench_threads_100000", "bench --preset tiny-transformer --threads 100000", 2,
       "--threads must be 0 \\(all cores\\) to 4096"},
      {"precision_fp16", g + " --precision fp16" + kOut, 2,
       "--precision must be fp32 or bf16, not 'fp16'"},
      {"matmul_bogus", g + " --matmul blas" + kOut, 2, "--matmul must be native or onednn"},
      {"seed_2_64", g + " --seed 18446744073709551616" + kOut, 2,
       "--seed must be an integer 0 to 18446744073709551615, or -1 for a random seed, not "
       "'18446744073709551616'"},
      {"seed_1e23", g + " --seed 1e23" + kOut, 2, "--seed must be an integer .* not '1e23'"},
      {"seed_minus_2", g + " --seed -2" + kOut, 2, "--seed must be an integer .* not '-2'"},
      {"make_model_seed_bad", "make-model --preset tiny-transformer --seed 1.5 --out {C}/m", 2,
       "--seed must be an integer .* not '1.5'"},
      // samplers (usage errors, exit 2)
      {"sampler_unknown", g + " --sampler dpm3" + kOut, 2,
       "--sampler: unknown sampler 'dpm3' \\(samplers: ddim, dpmpp-2m\\)"},
      {"dpm_steps_1000",
       "generate --model {M} --text hi --frames 20 --sampler dpmpp-2m --steps 1000" + kOut, 2,
       "--steps 1000: the dpmpp-2m sampler takes 1 to 999 steps"},
      {"dpm_steps_0",
       "generate --model {M} --text hi --frames 20 --sampler dpmpp-2m --steps 0" + kOut, 2,
       "--steps 0: the dpmpp-2m sampler takes 1 to 999 steps"},
      {"dpm_eta", g + " --sampler dpmpp-2m --eta 0.5" + kOut, 2,
       "--eta 0.5: the dpmpp-2m sampler is deterministic and has no eta"},
      {"inbetween_dpm",
       "inbetween --model {M} --text hi --steps 10 --motion {D}/gt.npy --sampler dpmpp-2m" + kOut,
       2, "--sampler dpmpp-2m: inbetween runs on DDIM only"},
      {"bench_dpm_steps", "bench --preset tiny-transformer --sampler dpmpp-2m --steps 1000", 2,
       "--steps 1000: the dpmpp-2m sampler takes 1 to 999 steps"},
      {"bench_sampler_unknown", "bench --preset tiny-transformer --sampler euler", 2,
       "--sampler: unknown sampler 'euler'"},
      // text and conditions
      {"text_invalid_utf8", "generate --model {M} --text $'ab\\xff\\xfe' --frames 20" + kOut, 2,
       "--text 1 of 1 \\(\"ab\\\\xff\\\\xfe\"\\) is not valid UTF-8 \\(byte 0xff at offset 2\\)"},
      {"text_invalid_utf8_second",
       "generate --model {M} --text fine --text $'b\\xc3' --frames 20" + kOut, 2,
       "--text 2 of 2 \\(\"b\\\\xc3\"\\) is not valid UTF-8"},
      {"text_257_prompts", "generate --model {M}" + many_texts(257) + kOut, 2,
       "257 prompts: at most 256 per run"},
      {"cond_width", "generate --model {M} --cond {D}/cond_w.npy --frames 20" + kOut, 1,
       "--cond .*: shape \\(1, 100\\), expected \\(\\*, 768\\)"},
      {"text_and_cond", g + " --cond {D}/cond.npy" + kOut, 2, "give --text or --cond, not both"},
      {"neither_text_nor_cond", "generate --model {M} --frames 20" + kOut, 2,
       "give --text \\(one or more\\) or --cond"},
      {"model_empty", "generate --model '' --text hi" + kOut, 2, "--model: the file name is empty"},
      {"noise_empty", kGen + "--noise ''" + kOut, 2, "--noise: the file name is empty"},
      {"seed_not_a_number", g + " --seed abc" + kOut, 2, "--seed must be an integer .* not 'abc'"},
      {"eta_nan", g + " --eta nan" + kOut, 2, "--eta must be 0 to 1, not nan"},
      {"noise_header_too_long", kGen + "--noise {D}/long_noise.npy" + kOut, 1,
       "--noise .*: shape \\(1, 100000, 524\\): axis 1 is at most 1000 \\(frames\\)"},
      {"noise_truncated", kGen + "--noise {D}/short_noise.npy" + kOut, 1,
       "--noise .*short_noise\\.npy: truncated \\.npy data \\(shape \\(1, 20, 524\\) needs "
       "41920 bytes, the file has 1000\\)"},
      {"model_nan_weight", kGen0 + "--model {D}/nan_weight.safetensors" + kOut, 1,
       "tensor 'decoder\\.net\\.blocks\\.1\\.ffn\\.linear1\\.weight' has nan at index 7 "
       "\\(weights must be finite\\)"},
      {"model_zero_std", kGen0 + "--model {D}/zero_std.safetensors" + kOut, 1,
       "tensor 'normalizer\\.std' has 0 at index 3 \\(a standard deviation must be positive\\)"},
      {"inspect_nan_weight", "inspect {D}/nan_weight.safetensors", 1, "has nan at index 7"},
      {"make_model_vocab_gzip_bomb",
       "make-model --preset tiny-transformer --vocab {D}/bomb.txt.gz --out {C}/m.safetensors", 1,
       "bomb\\.txt\\.gz decompresses to more than 64 MiB"},
      {"encode_257_prompts", "encode --model {M}" + many_texts(257) + kOut, 2,
       "257 prompts: at most 256 per run"},
      {"tokenize_missing_model", "tokenize --model {D}/nope.safetensors --text hi", 1,
       "nope\\.safetensors: cannot open for reading \\(No such file or directory\\)"},
      {"bench_missing_model", "bench --model {D}/nope.safetensors --steps 10", 1,
       "nope\\.safetensors: cannot open for reading"},
      {"tokenize_model_empty", "tokenize --model '' --text hi", 2,
       "--model: the file name is empty"},
      {"inspect_empty", "inspect ''", 2, "the file name is empty"},
      {"bench_frames_0", "bench --preset tiny-transformer --frames 0", 2,
       "--frames must be 1 to 1000, not 0"},
      {"bench_steps_37", "bench --preset tiny-transformer --steps 37", 2,
       "the nearest counts that work are 36 and 38"},
      // output paths
      {"out_folder_missing", g + " --out {C}/nodir/out.npy", 1, "folder .*nodir does not exist"},
      {"out_is_folder", g + " --out {C}", 1, "is a folder, not a file"},
      {"joints_folder_missing", g + kOut + " --joints {C}/nodir/j.npy", 1,
       "--joints .*nodir does not exist"},
      {"html_folder_missing", g + kOut + " --html {C}/nodir/v.html", 1,
       "--html .*nodir does not exist"},
      {"out_empty", g + " --out ''", 2, "--out: the file name is empty"},
      {"joints_empty", g + kOut + " --joints ''", 2, "--joints: the file name is empty"},
      {"html_empty", g + kOut + " --html ''", 2, "--html: the file name is empty"},
      {"dot_equals_out", g + kOut + " --dot {C}/out.npy", 1, "--dot .* is the same file as --out"},
      {"encode_out_empty", "encode --model {M} --text hi --out ''", 2,
       "--out: the file name is empty"},
      {"make_model_out_device", "make-model --preset tiny-transformer --out /dev/null", 1,
       "--out /dev/null is a character device"},
      {"make_model_out_is_the_std",
       "make-model --preset tiny-transformer --std {C}/s.npy --out {C}/s.npy", 1,
       "--out .*s\\.npy would overwrite the input --std", false, "cp {D}/cond.npy {C}/s.npy"},
      {"denoise_out_is_x",
       "denoise --model {M} --x {C}/x.npy --t {D}/t.npy --cond {D}/cond.npy --out {C}/x.npy", 1,
       "would overwrite the input --x", false, "cp {D}/noise.npy {C}/x.npy"},
      {"inbetween_out_is_motion",
       "inbetween --model {M} --text hi --steps 10 --motion {C}/g.npy --out {C}/g.npy", 1,
       "would overwrite the input --motion", false, "cp {D}/gt.npy {C}/g.npy"},
      {"out_name_too_long", g + " --out {C}/" + std::string(300, 'n') + ".npy", 1,
       "the file name is 304 bytes long, more than the 255 its folder allows"},
      {"out_is_fifo", g + " --out {C}/f", 1,
       "--out .*f is a FIFO, not a regular file: refusing to replace it", false, "mkfifo {C}/f"},
      {"out_is_device", g + " --out /dev/null", 1,
       "--out /dev/null is a character device, not a regular file: refusing to replace it"},
      {"out_is_symlink", g + " --out {C}/l", 1,
       "--out .*l is a symbolic link: refusing to replace it", false, "ln -s {C}.absent {C}/l"},
      {"out_equals_html", g + kOut + " --html {C}/out.npy", 1,
       "--html .*out\\.npy is the same file as --out .*out\\.npy"},
      {"out_equals_joints", g + " --out {C}/o.npy --joints {C}/./o.npy", 1,
       "--joints .*o\\.npy is the same file as --out"},
      {"out_is_the_model", "generate --text hi --model {C}/m.safetensors --out {C}/./m.safetensors",
       1, "--out .*m\\.safetensors would overwrite the input --model", false,
       "cp {M} {C}/m.safetensors"},
      {"out_is_a_hard_link_of_the_model",
       "generate --text hi --model {C}/m.safetensors --out {C}/h.safetensors", 1,
       "--out .*h\\.safetensors would overwrite the input --model", false,
       "cp {M} {C}/m.safetensors && ln {C}/m.safetensors {C}/h.safetensors"},
      {"model_is_a_symlink_to_out", "generate --text hi --model {C}/link --out {C}/m.safetensors",
       1, "would overwrite the input --model .*link", false,
       "cp {M} {C}/m.safetensors && ln -s {C}/m.safetensors {C}/link"},
      {"html_is_the_noise", kGen + "--noise {C}/n.npy" + kOut + " --html {C}/n.npy", 1,
       "--html .*n\\.npy would overwrite the input --noise", false, "cp {D}/noise.npy {C}/n.npy"},
      {"encode_out_is_the_model",
       "encode --model {C}/m.safetensors --text hi --out {C}/m.safetensors", 1,
       "would overwrite the input --model", false, "cp {M} {C}/m.safetensors"},
      {"write_error_says_why", "encode --model {M} --text hi" + kOut, 1,
       "--out .*out\\.npy: cannot write \\(File too large\\)", false, "ulimit -f 2"},
      // usage (exit 2)
      {"unknown_command", "frobnicate --model {M}", 2, "unknown command 'frobnicate'"},
      {"unknown_top_option", "--bogus", 2, "unknown option '--bogus'"},
      {"unknown_option", g + " --bogus 3" + kOut, 2, "not expected: .*--bogus"},
      {"missing_out", g, 2, "--out is required"},
      {"option_without_value", g + kOut + " --steps", 2, "--steps"},
      {"tokenize_without_text", "tokenize --model {M}", 2, "--text is required"},
      {"encode_without_text", "encode --model {M}" + kOut, 2, "--text is required"},
      {"bench_model_and_preset", "bench --model {M} --preset tiny-transformer", 2,
       "--model excludes --preset"},
      // other commands
      {"inspect_missing", "inspect {D}/nope.safetensors", 1, "nope\\.safetensors: cannot open"},
      {"inspect_npy", "inspect {D}/noise.npy", 1, "is a \\.npy array, not a model file"},
      {"make_model_unknown_preset", "make-model --preset huge --out {C}/m.safetensors", 2,
       "unknown preset 'huge' \\(presets: transformer"},
      {"make_model_std_zero",
       "make-model --preset tiny-transformer --std {D}/std0.npy --out {C}/m.safetensors", 1,
       "--std .*std0\\.npy: value 5 is 0\\.0+ \\(a standard deviation must be positive\\)"},
      {"bench_unknown_preset", "bench --preset huge", 2, "unknown preset 'huge'"},
      {"bench_neither", "bench --steps 10", 2, "give --model M or --preset NAME"},
      {"preset_name_escaped", "make-model --preset $'\\x1b[31mhuge\\x07' --out {C}/m", 2,
       "unknown preset '\\\\x1b\\[31mhuge\\\\x07'"},
      {"encode_bad_utf8", "encode --model {M} --text $'\\xc3'" + kOut, 2,
       "--text 1 of 1 .* is not valid UTF-8"},
      {"tokenize_bad_utf8", "tokenize --model {M} --text $'\\xc3'", 2, "is not valid UTF-8"},
      {"denoise_x_shape",
       "denoise --model {M} --x {D}/noise_w.npy --t {D}/t.npy --cond {D}/cond.npy" + kOut, 1,
       "--x .*: shape \\(1, 20, 100\\)"},
      {"denoise_t_shape",
       "denoise --model {M} --x {D}/noise.npy --t {D}/t2.npy --cond {D}/cond.npy" + kOut, 1,
       "--t .*: expected 1 integer timesteps, got \\(1, 2\\)"},
      {"denoise_cond_width",
       "denoise --model {M} --x {D}/noise.npy --t {D}/t.npy --cond {D}/cond_w.npy" + kOut, 1,
       "--cond .*: shape \\(1, 100\\), expected \\(1, 768\\)"},
      {"denoise_t_1000",
       "denoise --model {M} --x {D}/noise.npy --t {D}/t1000.npy --cond {D}/cond.npy" + kOut, 1,
       "--t .*: timestep 1000 outside 0\\.\\.999"},
      {"denoise_cfg_nan",
       "denoise --model {M} --x {D}/noise.npy --t {D}/t.npy --cond {D}/cond.npy --cfg nan" + kOut,
       2, "--cfg must be 0 to 100, not nan"},
      {"denoise_1001_frames",
       "denoise --model {M} --x {D}/x1001.npy --t {D}/t.npy --cond {D}/cond.npy" + kOut, 1,
       "--x .*: shape \\(1, 1001, 524\\): axis 1 is at most 1000 \\(frames\\)"},
      {"inbetween_motion_shape",
       "inbetween --model {M} --text hi --steps 10 --motion {D}/gt_w.npy" + kOut, 1,
       "--motion .*: shape \\(20, 262\\), expected \\(\\*, 2, 262\\)"},
      {"inbetween_ratio",
       "inbetween --model {M} --text hi --steps 10 --motion {D}/gt.npy --ratio 0.7" + kOut, 2,
       "--ratio must be in \\[0, 0.5\\)"},
      {"inbetween_batch_of_2",
       "inbetween --model {M} --text hi --steps 10 --motion {D}/gt_b2.npy" + kOut, 1,
       "--motion .*: shape \\(2, 20, 2, 262\\), expected \\(\\*, 2, 262\\) or \\(1, \\*, 2, "
       "262\\)"},
      {"inbetween_ratio_nan",
       "inbetween --model {M} --text hi --steps 10 --motion {D}/gt.npy --ratio nan" + kOut, 2,
       "--ratio must be in \\[0, 0.5\\)"},
      {"inbetween_ratio_keeps_no_frame",
       "inbetween --model {M} --text hi --steps 10 --motion {D}/gt.npy --ratio 0.01" + kOut, 1,
       "--ratio 0.01 of 20 frames keeps no frame at either end.*give --ratio 0.05 or more"},
      {"inbetween_two_texts",
       "inbetween --model {M} --text a --text b --steps 10 --motion {D}/gt.npy" + kOut, 2,
       "inbetween takes one --text"},
  };
}

void PrintTo(const Case& c, std::ostream* os) { *os << c.name << ": timotion " << c.args; }

class CliErrors : public ::testing::TestWithParam<Case> {};

// Regular files of a folder with their contents.
std::map<std::string, std::string> snapshot(const std::string& dir) {
  std::map<std::string, std::string> files;
  for (auto& e : fs::recursive_directory_iterator(dir))
    if (e.is_regular_file()) {
      std::vector<uint8_t> b = tmo::read_file(e.path().string());
      files[e.path().string()] = std::string(b.begin(), b.end());
    }
  return files;
}

TEST_P(CliErrors, OneLineExitCodeNoOutput) {
  const Case& c = GetParam();
  if (c.needs_non_root && ::geteuid() == 0)
    GTEST_SKIP() << "running as root, which can read a chmod 000 file: the unreadable-file "
                    "case cannot fail here (model_is_folder covers open failures)";
  const Inputs& in = inputs();
  ASSERT_FALSE(HasFailure());
  std::string C = tmo::test::temp_dir();
  auto expand = [&](const std::string& s) {
    return tmo::test::expand(s, {{"{M}", in.model}, {"{D}", in.dir}, {"{C}", C}});
  };
  if (!c.setup.empty()) {
    auto s = run("bash -c " + shell_quote(expand(c.setup)));
    ASSERT_EQ(s.code, 0) << c.setup << ": " << s.err;
  }
  const auto before = snapshot(C);
  // `timeout`: a run that blocks (a FIFO opened for reading waits for a writer) fails the case.
  std::string cmd = "timeout 60 " + shell_quote(tmo::test::timotion_exe()) + " " + expand(c.args);
  if (!c.setup.empty() && c.setup.rfind("ulimit", 0) == 0) cmd = expand(c.setup) + "; " + cmd;
  auto r = run("exec bash -c " + shell_quote(cmd));
  SCOPED_TRACE(cmd);
  EXPECT_TRUE(tmo::test::fails_with_one_line(r, c.code, c.message));
  // Nothing on the terminal but printable text (the input's control characters are escaped).
  for (char ch : r.err)
    EXPECT_TRUE(ch == '\n' || static_cast<unsigned char>(ch) >= 0x20) << "raw byte " << int(ch);
  // Nothing written, nothing changed: the case's folder holds what its setup made (temporary
  // files included).
  EXPECT_EQ(snapshot(C), before) << "files left behind or changed in " << C;
}

INSTANTIATE_TEST_SUITE_P(Table, CliErrors, ::testing::ValuesIn(cases()),
                         [](const auto& info) { return std::string(info.param.name); });

// A bad output path fails before the (slow) model is even built: here the embedded default
// model, whose making takes far longer than the check, is never loaded.
TEST(CliErrorsEarly, BadOutputFailsBeforeLoadingTheModel) {
  std::string C = tmo::test::temp_dir();
  for (const std::string opt : {"--out", "--joints", "--html"}) {
    std::string extra = opt == "--out" ? "" : " --out " + shell_quote(C + "/o.npy");
    auto r = run(shell_quote(tmo::test::timotion_exe()) + " generate --text hi " + opt + " " +
                 shell_quote(C + "/nodir/x") + extra);
    EXPECT_EQ(r.code, 1) << r.err;
    EXPECT_EQ(r.err.find("note:"), std::string::npos) << opt << ": the model was loaded:\n"
                                                      << r.err;
    EXPECT_NE(r.err.find("does not exist"), std::string::npos) << r.err;
  }
}

// Every subcommand the CLI lists has its failures in the table (or, for the ones named here,
// in the test file given): a new command without error cases fails this.
TEST(CliErrorsEarly, TableCoversEverySubcommand) {
  const std::map<std::string, std::string> elsewhere = {{"embed", "test_e2e_evaluate_cli"},
                                                        {"evaluate", "test_e2e_evaluate_cli"},
                                                        {"batch", "test_e2e_batch"}};
  auto r = run(shell_quote(tmo::test::timotion_exe()) + " --help");
  ASSERT_EQ(r.code, 0) << r.err;
  const size_t at = r.out.find("Subcommands:\n");
  ASSERT_NE(at, std::string::npos) << r.out;
  std::istringstream list(r.out.substr(at));
  std::string line;
  std::getline(list, line);
  int commands = 0;
  while (std::getline(list, line)) {
    std::istringstream words(line);
    std::string name;
    if (!(words >> name)) continue;
    ++commands;  // the listed commands, the ones checked elsewhere too
    size_t n = 0;
    for (const Case& c : cases()) n += c.args.rfind(name + " ", 0) == 0;
    if (!elsewhere.count(name)) {
      EXPECT_GT(n, 0u) << "no error case for `timotion " << name << "`";
    }
  }
  EXPECT_GE(commands, 11);
}

}  // namespace
