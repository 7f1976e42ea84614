// The installed package: `cmake --install` into a temporary prefix, then examples/ (embed.c)
// built against it twice, with find_package(timotion) and with pkg-config, and run on a
// tiny-transformer model.
#include <gtest/gtest.h>

#include <filesystem>
#include <string>

#include "support/support.h"

namespace {

using tmo::test::run;
using tmo::test::shell_quote;

struct Installed {
  std::string prefix, model;
};

const Installed& installed() {
  static const Installed in = [] {
    Installed i;
    std::string dir = tmo::test::temp_dir();
    i.prefix = dir + "/prefix";
    i.model = dir + "/tiny.safetensors";
    std::string build = std::filesystem::path(tmo::test::bin_dir()).parent_path().string();
    auto r = run("cmake --install " + shell_quote(build) + " --prefix " + shell_quote(i.prefix));
    EXPECT_EQ(r.code, 0) << r.out << r.err;
    r = run(tmo::test::timotion_exe() + " make-model --preset tiny-transformer --seed 1 --out " +
            shell_quote(i.model));
    EXPECT_EQ(r.code, 0) << r.err;
    return i;
  }();
  return in;
}

TEST(Package, InstallsHeadersLibraryAndConfigs) {
  const Installed& in = installed();
  for (const char* f :
       {"include/timotion.h", "include/timotion.hpp", "lib/libtimotion.so",
        "lib/cmake/timotion/timotionConfig.cmake", "lib/cmake/timotion/timotionConfigVersion.cmake",
        "lib/cmake/timotion/timotionTargets.cmake", "lib/pkgconfig/timotion.pc", "bin/timotion"})
    EXPECT_TRUE(std::filesystem::exists(in.prefix + "/" + f)) << f;
  // Only the C API is exported from the shared library.
  auto r = run("nm -D --defined-only " + shell_quote(in.prefix + "/lib/libtimotion.so") +
               " | awk '$2 == \"T\" {print $3}' | grep -v '^tm_' | grep -v '^_init$' | "
               "grep -v '^_fini$'");
  EXPECT_EQ(r.out, "") << "exported symbols besides tm_*";
  r = run("nm -D --defined-only " + shell_quote(in.prefix + "/lib/libtimotion.so") +
          " | grep -c ' T tm_'");
  EXPECT_EQ(r.out, "15\n");
}

TEST(Package, FindPackageBuildsAndRunsEmbed) {
  const Installed& in = installed();
  std::string b = tmo::test::temp_dir() + "/examples";
  auto r = run("cmake -S " + shell_quote(tmo::test::source_dir() + "/examples") + " -B " +
               shell_quote(b) + " -DCMAKE_PREFIX_PATH=" + shell_quote(in.prefix) +
               " && cmake --build " + shell_quote(b));
  ASSERT_EQ(r.code, 0) << r.out << r.err;
  r = run(shell_quote(b + "/embed") + " " + shell_quote(in.model));
  EXPECT_EQ(r.code, 0) << r.out << r.err;
  EXPECT_NE(r.out.find("checksum"), std::string::npos) << r.out;
  EXPECT_NE(r.out.find("10 progress calls"), std::string::npos) << r.out;
  // Bad usage and a bad model fail cleanly.
  EXPECT_EQ(run(shell_quote(b + "/embed")).code, 2);
  r = run(shell_quote(b + "/embed") + " /nonexistent.safetensors");
  EXPECT_EQ(r.code, 1);
  EXPECT_NE(r.err.find("I/O error"), std::string::npos) << r.err;
}

TEST(Package, PkgConfigBuildsAndRunsEmbed) {
  const Installed& in = installed();
  std::string d = tmo::test::temp_dir(),
              env = "PKG_CONFIG_PATH=" + shell_quote(in.prefix + "/lib/pkgconfig");
  auto r = run(env + " pkg-config --cflags --libs timotion");
  ASSERT_EQ(r.code, 0) << r.err;
  EXPECT_NE(r.out.find("-ltimotion"), std::string::npos) << r.out;
  r = run("cc -std=c99 -Wall -Wextra -Werror " +
          shell_quote(tmo::test::source_dir() + "/examples/embed.c") + " -o " +
          shell_quote(d + "/embed") + " $(" + env + " pkg-config --cflags --libs timotion)");
  ASSERT_EQ(r.code, 0) << r.out << r.err;
  r = run("LD_LIBRARY_PATH=" + shell_quote(in.prefix + "/lib") + " " + shell_quote(d + "/embed") +
          " " + shell_quote(in.model));
  EXPECT_EQ(r.code, 0) << r.out << r.err;
  // Both builds of the example print the same checksum (the same library, seed and model).
  std::string b = tmo::test::temp_dir() + "/examples";
  auto r2 = run("cmake -S " + shell_quote(tmo::test::source_dir() + "/examples") + " -B " +
                shell_quote(b) + " -DCMAKE_PREFIX_PATH=" + shell_quote(in.prefix) +
                " >/dev/null && cmake --build " + shell_quote(b) + " >/dev/null && " +
                shell_quote(b + "/embed") + " " + shell_quote(in.model));
  ASSERT_EQ(r2.code, 0) << r2.err;
  EXPECT_EQ(r.out, r2.out);
}

}  // namespace
