// Inputs the fuzz targets (tests/fuzz, tools/fuzz.sh) found to crash, inline, each with the
// behaviour its fix gives. Sanitizer-only findings (UBSan) fail only in the asan build.
#include <gtest/gtest.h>

#include <string>

#include "graph/npy.h"
#include "models/config.h"
#include "models/synthetic.h"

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

// Issue 19, item 17: headers NumPy reads differently were read by a first-match search. A
// repeated key (Python keeps the last, the old reader the first), a descr without its closing
// quote, an unknown key, a one-value "tuple" without a comma, text after the dict: refused.
std::string npy_error(const std::string& dict) {
  std::string h = dict;
  while ((10 + h.size() + 1) % 64) h += ' ';
  h += '\n';
  std::string f =
      std::string("\x93NUMPY\x01\x00", 8) + char(h.size()) + '\0' + h + std::string(64, '\0');
  try {
    parse_npy(reinterpret_cast<const uint8_t*>(f.data()), f.size(), "a.npy");
  } catch (const Error& e) {
    return e.what();
  }
  return "OK";
}

TEST(FuzzRegressions, NpyHeaderIsReadAsNumPyReadsItOrRefused) {
  EXPECT_EQ(npy_error("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), }"), "OK");
  EXPECT_EQ(npy_error("{\"descr\": \"<f4\", \"fortran_order\": False, \"shape\": (6,)}"), "OK");
  EXPECT_EQ(npy_error("{'descr': '<f4', 'fortran_order': False, 'shape': (2, 3), 'shape': (1,), }"),
            "a.npy: malformed .npy header: key 'shape' appears twice");
  EXPECT_EQ(npy_error("{'descr': '<f4x, 'fortran_order': False, 'shape': (2,), }"),
            "a.npy: malformed .npy header: expected ',' or '}' at offset 18");
  EXPECT_EQ(npy_error("{'descr': '<f4, 'fortran_order': False, 'shape': (2,) }"),
            "a.npy: malformed .npy header: expected ',' or '}' at offset 17");
  EXPECT_EQ(npy_error("{'descr': '<f4', 'fortran_order': False, 'shape': (2,), 'x': 1}"),
            "a.npy: malformed .npy header: unexpected key 'x' (NumPy's are descr, fortran_order, "
            "shape)");
  EXPECT_EQ(npy_error("{'descr': '<f4', 'fortran_order': False, 'shape': (2), }"),
            "a.npy: malformed .npy header: shape (2) is not a tuple");
  EXPECT_EQ(npy_error("{'descr': '<f4', 'fortran_order': False, 'shape': (2,), } junk"),
            "a.npy: malformed .npy header: unexpected text after the header dict");
  EXPECT_EQ(npy_error("{'descr': '<f4"),
            "a.npy: malformed .npy header: descr has no closing quote");
  EXPECT_EQ(npy_error("{'descr': '<f4', 'shape': (2,), }"),
            "a.npy: malformed .npy header: no 'fortran_order'");
  EXPECT_EQ(npy_error("{'descr': '<f4', 'fortran_order': 0, 'shape': (2,), }"),
            "a.npy: malformed .npy header: fortran_order is not True or False");
  EXPECT_EQ(npy_error("{'descr': '<f4', 'fortran_order': False, 'shape': (1,1,1,1,1,1,1,1,1), }"),
            "a.npy: malformed .npy header: shape has more than 8 dimensions");
  EXPECT_EQ(npy_error("{'descr': '<f4', 'fortran_order': False, 'shape': (-2,), }"),
            "a.npy: malformed .npy header: shape holds something other than non-negative "
            "integers");
}

// fuzz_config: an evaluator config with train_steps 3639 and max_len 2000 tripped the target's
// own check max_len >= train_steps, a generator's rule (its timestep embedding has a row per
// training step). The evaluator has no diffusion: it is accepted, and a generator is refused.
TEST(FuzzRegressions, TrainStepsBindGeneratorsOnly) {
  ModelConfig e = preset_config("evaluator");
  e.train_steps = 3639;
  e.max_len = 2000;
  EXPECT_NO_THROW(validate_config(e, "evaluator"));
  EXPECT_EQ(config_to_json(config_from_json(config_to_json(e), "again")), config_to_json(e));
  ModelConfig g = preset_config("transformer");
  g.train_steps = 3639;
  g.max_len = 5000;
  try {
    validate_config(g, "transformer");
    ADD_FAILURE() << "a generator with 3639 training steps was accepted";
  } catch (const Error& x) {
    EXPECT_NE(std::string(x.what()).find("train_steps"), std::string::npos) << x.what();
  }
}

}  // namespace
}  // namespace tmo
