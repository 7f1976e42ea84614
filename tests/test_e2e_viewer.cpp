// The HTML viewer renders in headless Chromium: tools/check_viewer.sh screenshots a tiny
// generated motion and checks both skeletons, the title and the framing. Skips without Chromium.
#include "support/support.h"

TEST(Viewer, RendersBothSkeletonsInHeadlessChromium) {
  std::string png = tmo::test::temp_dir() + "/viewer.png";
  auto r = tmo::test::run(
      tmo::test::shell_quote(tmo::test::source_dir() + "/tools/check_viewer.sh") + " " +
      tmo::test::shell_quote(png) + " " + tmo::test::shell_quote(tmo::test::timotion_exe()));
  if (r.code == 77) GTEST_SKIP() << r.err;
  EXPECT_EQ(r.code, 0) << r.out << r.err;
}
