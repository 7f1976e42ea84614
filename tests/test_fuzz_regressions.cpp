// Inputs the fuzz targets (tests/fuzz, tools/fuzz.sh) found to crash, inline, each with the
// behaviour its fix gives. Sanitizer-only findings (UBSan) fail only in the asan build.
#include <gtest/gtest.h>

#include <string>

#include "graph/npy.h"

namespace tmo {
namespace {

// fuzz_npy: an empty float32 array (shape (0, 3), no data bytes) made parse_npy call
// memcpy(nullptr, src, 0) (an empty vector's data()): undefined behaviour, UBSan
// "null pointer passed as argument 1". Same for int32.
std::string npy_header(const std::string& descr) {
  std::string h = "{'descr': '" + descr + "', 'fortran_order': False, 'shape': (0, 3), }";
  h.resize(117, ' ');
  return std::string("\x93NUMPY\x01\x00v\x00", 10) + h + "\n";
}

TEST(FuzzRegressions, NpyEmptyArrayCopiesNothing) {
  const std::string f4 = npy_header("<f4");
  ASSERT_EQ(f4.size(), 128u);
  NpyArray a = parse_npy(reinterpret_cast<const uint8_t*>(f4.data()), f4.size(), "empty");
  EXPECT_EQ(a.shape, (std::vector<int64_t>{0, 3}));
  EXPECT_FALSE(a.is_int);
  EXPECT_TRUE(a.f32.empty());
  const std::string i4 = npy_header("<i4");
  NpyArray b = parse_npy(reinterpret_cast<const uint8_t*>(i4.data()), i4.size(), "empty");
  EXPECT_TRUE(b.is_int);
  EXPECT_EQ(b.numel(), 0);
  EXPECT_TRUE(b.i32.empty());
}

}  // namespace
}  // namespace tmo
