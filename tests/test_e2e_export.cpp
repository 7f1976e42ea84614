// Animation export end to end (docs/motion-format.md): motion synthesized from known rotations
// exported and read back by independent readers (tests/export_check.py: its own BVH parser
// and FK, numpy.load of the .npz), the engine's own output against its 6-D features, a real
// importer (assimp) reading the BVH, and the CLI's refusals.
#include <cstdlib>
#include <filesystem>

#include "graph/npy.h"
#include "models/export_bvh.h"
#include "models/export_smpl.h"
#include "support/cli_failure.h"
#include "support/motion_synth.h"
#include "support/support.h"

namespace fs = std::filesystem;
using tmo::test::run;
using tmo::test::shell_quote;

namespace {

std::string check_py() {
  return "/usr/bin/python3 " + shell_quote(tmo::test::source_dir() + "/tests/export_check.py");
}
std::string exe() { return shell_quote(tmo::test::timotion_exe()); }

void put(const std::string& path, const std::string& bytes) {
  tmo::write_file_atomic(path, bytes.data(), bytes.size());
}

// The synthesized clip (4 s) exported by the library into dir: p1/p2 .bvh and .npz, the
// expected values, and the motion itself as motion.npy (T, 2, 262).
tmo::test::SynthMotion export_synth(const std::string& dir) {
  tmo::test::SynthMotion s = tmo::test::synth_motion(120);
  for (int p = 0; p < 2; ++p) {
    std::string n = dir + "/p" + std::to_string(p + 1);
    put(n + ".bvh", tmo::motion::bvh_file(s.motion.data(), s.T, p));
    std::vector<uint8_t> z = tmo::motion::smpl_npz(s.motion.data(), s.T, p);
    put(n + ".npz", std::string(z.begin(), z.end()));
  }
  tmo::test::write_expected(s, dir);
  tmo::write_npy(dir + "/motion.npy", s.motion.data(), {s.T, 2, 262});
  return s;
}

TEST(Export, RoundTripThroughIndependentReaders) {
  std::string d = tmo::test::temp_dir();
  export_synth(d);
  auto r = run(check_py() + " roundtrip " + shell_quote(d));
  EXPECT_EQ(r.code, 0) << r.out << r.err;
  std::printf("%s", r.out.c_str());
  // The README's picture: both re-imported skeletons drawn by the independent reader.
  if (const char* png = std::getenv("TIMOTION_EXPORT_PICTURE")) {
    r = run(check_py() + " render " + shell_quote(d + "/p1.bvh") + " " +
            shell_quote(d + "/p2.bvh") + " " + shell_quote(png));
    EXPECT_EQ(r.code, 0) << r.out << r.err;
  }
}

const std::string& tiny_model() {
  static std::string path = [] {
    std::string p = tmo::test::temp_dir() + "/m.safetensors";
    auto r = run(exe() + " make-model --preset tiny-transformer --seed 1 --out " + shell_quote(p));
    EXPECT_EQ(r.code, 0) << r.err;
    return p;
  }();
  return path;
}

// The engine's own output (random weights): the exported local rotations are the decoded 6-D
// features and the root follows joint 0, for every item and person.
TEST(Export, EngineOutputMatchesItsFeatures) {
  std::string d = tmo::test::temp_dir();
  auto r = run(exe() + " generate --model " + shell_quote(tiny_model()) +
               " --text 'two people hug' --text 'one pushes the other' --frames 40 --steps 2 "
               "--out " +
               shell_quote(d + "/m.npy") + " --bvh " + shell_quote(d + "/a") + " --smpl " +
               shell_quote(d + "/a"));
  ASSERT_EQ(r.code, 0) << r.err;
  for (const char* f :
       {"a_0_p1.bvh", "a_0_p2.bvh", "a_1_p1.bvh", "a_1_p2.bvh", "a_0_p1.npz", "a_1_p2.npz"})
    EXPECT_TRUE(fs::exists(d + "/" + f)) << f;
  r = run(check_py() + " engine " + shell_quote(d + "/m.npy") + " " + shell_quote(d + "/a"));
  EXPECT_EQ(r.code, 0) << r.out << r.err;
  std::printf("%s", r.out.c_str());
}

// inbetween takes the same options; --foot-lock and --template-lengths change the legs and the
// offsets only, so the files are still complete BVH / npz.
TEST(Export, InbetweenWithFootLockAndTemplateLengths) {
  std::string d = tmo::test::temp_dir();
  export_synth(d);
  auto r = run(exe() + " inbetween --model " + shell_quote(tiny_model()) +
               " --text 'two people walk' --steps 2 --motion " + shell_quote(d + "/motion.npy") +
               " --out " + shell_quote(d + "/ib.npy") + " --bvh " + shell_quote(d + "/ib") +
               " --smpl " + shell_quote(d + "/ib") + " --foot-lock --template-lengths");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_FALSE(tmo::read_file(d + "/ib_0_p2.bvh").empty());
  auto bytes = tmo::read_file(d + "/ib_0_p1.bvh");
  std::string text(bytes.begin(), bytes.end());
  EXPECT_NE(text.find("Frames: 120\n"), std::string::npos);
  // Template lengths: the left knee's offset is the template's.
  EXPECT_NE(text.find("OFFSET 0.034277 -0.375199 -0.004496"), std::string::npos);
  EXPECT_TRUE(fs::exists(d + "/ib_0_p2.npz"));
}

// All-zero input (zero 6-D rotations, every joint at the origin) keeps its ends through
// in-betweening: the files hold numbers, never `nan`.
TEST(Export, DegenerateMotionGivesFiniteFiles) {
  std::string d = tmo::test::temp_dir();
  std::vector<float> zeros(size_t(20 * 2 * 262), 0.f);
  tmo::write_npy(d + "/zeros.npy", zeros.data(), {20, 2, 262});
  auto r = run(exe() + " inbetween --model " + shell_quote(tiny_model()) +
               " --text hi --steps 2 --motion " + shell_quote(d + "/zeros.npy") + " --out " +
               shell_quote(d + "/o.npy") + " --bvh " + shell_quote(d + "/z"));
  ASSERT_EQ(r.code, 0) << r.err;
  for (const char* f : {"/z_0_p1.bvh", "/z_0_p2.bvh"}) {
    std::vector<uint8_t> b = tmo::read_file(d + f);
    std::string text(b.begin(), b.end());
    EXPECT_EQ(text.find("nan"), std::string::npos) << f;
    EXPECT_EQ(text.find("inf"), std::string::npos) << f;
  }
}

bool have_assimp() { return run("command -v assimp").code == 0; }

// A real consumer: assimp (Debian's assimp-utils) imports the BVH; its scene is exported to
// JSON and checked: 22 joints with the right parents, 120 frames at 30 per second, the root
// path, and every joint's position by FK on assimp's own keys.
TEST(Export, AssimpImportsTheBvh) {
  if (!have_assimp())
    GTEST_SKIP() << "assimp is not installed (tools/install-deps.sh --export-check): skipping";
  std::string d = tmo::test::temp_dir();
  export_synth(d);
  for (int p = 1; p <= 2; ++p) {
    std::string n = d + "/p" + std::to_string(p);
    auto r = run("assimp export " + shell_quote(n + ".bvh") + " " + shell_quote(n + ".json") +
                 " -fassjson");
    ASSERT_EQ(r.code, 0) << r.out << r.err;
    r = run(check_py() + " assimp " + shell_quote(n + ".json") + " " + shell_quote(d) + " " +
            std::to_string(p));
    EXPECT_EQ(r.code, 0) << r.out << r.err;
    std::printf("%s", r.out.c_str());
  }
}

struct Bad {
  const char* name;
  std::string args;  // {M} the model, {C} the case's folder (empty at the start)
  int code;
  const char* message;
};

TEST(Export, BadInputOneLineAndNoFile) {
  const std::string g = "generate --model {M} --text hi --frames 10 --steps 2 ";
  const std::vector<Bad> cases = {
      {"bvh_folder_missing", g + "--out {C}/o.npy --bvh {C}/nodir/x", 1,
       "--bvh .*nodir/x: folder .*nodir does not exist"},
      {"smpl_folder_missing", g + "--out {C}/o.npy --smpl {C}/nodir/x", 1,
       "--smpl .*nodir/x: folder .*nodir does not exist"},
      {"bvh_is_folder", g + "--out {C}/o.npy --bvh {C}", 1,
       "--bvh .* is a folder: give a file prefix"},
      {"bvh_is_out", g + "--out {C}/o.npy --bvh {C}/o.npy", 1,
       "--bvh .*o\\.npy is also the --out path"},
      {"out_overwritten", g + "--out {C}/x_0_p2.bvh --bvh {C}/x", 1,
       "--out .*x_0_p2\\.bvh would be overwritten by the files of --bvh"},
      {"html_overwritten", g + "--out {C}/o.npy --html {C}/./s_3_p1.npz --smpl {C}/../{CN}/s", 1,
       "--html .* would be overwritten by the files of --smpl"},
      // kept ends of 3.4e38 overflow when normalized: the sample is not finite
      {"non_finite_motion",
       "inbetween --model {M} --text hi --steps 2 --motion {C0}/huge.npy --out {C}/o.npy "
       "--joints {C}/j.npy --html {C}/v.html --bvh {C}/x --smpl {C}/x",
       1, "not finite"},
      {"inbetween_bvh_folder_missing",
       "inbetween --model {M} --text hi --steps 2 --motion {C0}/motion.npy --out {C}/o.npy "
       "--bvh {C}/nodir/x",
       1, "--bvh .*does not exist"},
      {"bvh_without_value", g + "--out {C}/o.npy --bvh", 2, "--bvh"},
      {"smpl_without_value", g + "--out {C}/o.npy --smpl", 2, "--smpl"},
  };
  std::string c0 = tmo::test::temp_dir();
  tmo::test::SynthMotion s = tmo::test::synth_motion(20);
  tmo::write_npy(c0 + "/motion.npy", s.motion.data(), {s.T, 2, 262});
  std::vector<float> huge(s.motion.size(), 3.4e38f);
  tmo::write_npy(c0 + "/huge.npy", huge.data(), {s.T, 2, 262});
  for (const Bad& c : cases) {
    SCOPED_TRACE(c.name);
    const std::string C = tmo::test::temp_dir();
    auto r = run(exe() + " " +
                 tmo::test::expand(c.args, {{"{M}", tiny_model()},
                                            {"{C0}", c0},
                                            {"{CN}", fs::path(C).filename().string()},
                                            {"{C}", C}}));
    EXPECT_TRUE(tmo::test::fails_with_one_line(r, c.code, c.message, " frames, "));
    for (auto& e : fs::recursive_directory_iterator(C))
      EXPECT_FALSE(e.is_regular_file()) << "left behind: " << e.path();
  }
}

}  // namespace
