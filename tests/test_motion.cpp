// The motion format's math (models/motion.h) against plain references: 6-D decoding, the 3x3
// SVD and Kabsch, Euler angles (both orders, unwrapping), axis-angle, forward kinematics and
// the whole solve on synthesized motion, bone lengths, foot lock; the exporters' bytes.
#include <cmath>
#include <limits>
#include <random>
#include <regex>
#include <sstream>

#include <zlib.h>

#include "graph/npy.h"
#include "kernels/error.h"
#include "models/export_bvh.h"
#include "models/export_smpl.h"
#include "models/motion.h"
#include "support/motion_synth.h"
#include "support/support.h"

namespace m = tmo::motion;
using m::Mat3;
using m::Vec3;

namespace {

const double kPi = 3.14159265358979323846;

double max_diff(const Mat3& a, const Mat3& b) {
  double d = 0;
  for (int i = 0; i < 9; ++i) d = std::max(d, std::fabs(a[i] - b[i]));
  return d;
}
double max_diff(const Vec3& a, const Vec3& b) {
  return std::max({std::fabs(a[0] - b[0]), std::fabs(a[1] - b[1]), std::fabs(a[2] - b[2])});
}
// The reference product: a plain triple loop.
Mat3 ref_mul(const Mat3& a, const Mat3& b) { return tmo::test::mat_mul(a, b); }
Mat3 ref_t(const Mat3& a) {
  Mat3 r;
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j) r[3 * i + j] = a[3 * j + i];
  return r;
}
// A rotation from a random unit quaternion.
Mat3 random_rotation(std::mt19937& g) {
  std::normal_distribution<double> n;
  double w = n(g), x = n(g), y = n(g), z = n(g), s = std::sqrt(w * w + x * x + y * y + z * z);
  w /= s, x /= s, y /= s, z /= s;
  return {1 - 2 * (y * y + z * z), 2 * (x * y - w * z),     2 * (x * z + w * y),
          2 * (x * y + w * z),     1 - 2 * (x * x + z * z), 2 * (y * z - w * x),
          2 * (x * z - w * y),     2 * (y * z + w * x),     1 - 2 * (x * x + y * y)};
}
// Rx, Ry, Rz written out.
Mat3 rx(double a) { return {1, 0, 0, 0, std::cos(a), -std::sin(a), 0, std::sin(a), std::cos(a)}; }
Mat3 ry(double a) { return {std::cos(a), 0, std::sin(a), 0, 1, 0, -std::sin(a), 0, std::cos(a)}; }
Mat3 rz(double a) { return {std::cos(a), -std::sin(a), 0, std::sin(a), std::cos(a), 0, 0, 0, 1}; }

void expect_rotation(const Mat3& r, double tol) {
  EXPECT_LT(max_diff(ref_mul(r, ref_t(r)), m::identity()), tol);
  EXPECT_NEAR(m::det(r), 1.0, tol);
}

TEST(Motion, Rot6dDecodesTheFirstTwoColumnsRowMajor) {
  std::mt19937 g(1);
  for (int i = 0; i < 50; ++i) {
    Mat3 r = random_rotation(g);
    // The layout of the doc: [R00, R01, R10, R11, R20, R21].
    float d6[6] = {float(r[0]), float(r[1]), float(r[3]), float(r[4]), float(r[6]), float(r[7])};
    EXPECT_LT(max_diff(m::rot6d_to_matrix(d6), r), 1e-6);
    float back[6];
    m::matrix_to_rot6d(r, back);
    for (int k = 0; k < 6; ++k) EXPECT_EQ(back[k], d6[k]);
  }
  // Not orthonormal input: Gram-Schmidt on the columns, written out by hand.
  const float d6[6] = {2, 1, 0, 1, 0, 1};  // a1 = (2, 0, 0), a2 = (1, 1, 1)
  Mat3 want = {1,
               0,
               0,
               0,
               1 / std::sqrt(2.0),
               -1 / std::sqrt(2.0),
               0,
               1 / std::sqrt(2.0),
               1 / std::sqrt(2.0)};
  EXPECT_LT(max_diff(m::rot6d_to_matrix(d6), want), 1e-12);
  // Degenerate: zero, and two parallel columns; a rotation all the same, the first column kept.
  const float zero[6] = {0, 0, 0, 0, 0, 0}, parallel[6] = {0, 0, 3, 6, 0, 0};
  expect_rotation(m::rot6d_to_matrix(zero), 1e-12);
  Mat3 p = m::rot6d_to_matrix(parallel);
  expect_rotation(p, 1e-12);
  EXPECT_LT(max_diff(Vec3{p[0], p[3], p[6]}, Vec3{0, 1, 0}), 1e-15);
}

TEST(Motion, Svd3ReconstructsWithRotationsAndOrderedValues) {
  std::mt19937 g(2);
  std::normal_distribution<double> n;
  std::vector<Mat3> cases;
  for (int i = 0; i < 200; ++i) {
    Mat3 a;
    for (double& x : a) x = n(g);
    cases.push_back(a);
  }
  Mat3 r = random_rotation(g), q = random_rotation(g);
  cases.push_back({});                                                          // zero
  cases.push_back(m::identity());                                               // repeated values
  cases.push_back(ref_mul(r, ref_mul(Mat3{3, 0, 0, 0, 3, 0, 0, 0, 1}, q)));     // two equal
  cases.push_back(ref_mul(r, ref_mul(Mat3{2, 0, 0, 0, 1, 0, 0, 0, 0}, q)));     // rank 2
  cases.push_back(ref_mul(r, ref_mul(Mat3{2, 0, 0, 0, 0, 0, 0, 0, 0}, q)));     // rank 1
  cases.push_back(ref_mul(r, ref_mul(Mat3{2, 0, 0, 0, 1, 0, 0, 0, -0.5}, q)));  // det < 0
  cases.push_back({1e-9, 2e-9, 0, 0, 1e-9, 0, 3e-9, 0, 1e-9});                  // tiny
  for (const Mat3& a : cases) {
    Mat3 u, v;
    Vec3 s;
    m::svd3(a, u, s, v);
    double scale = 0;
    for (double x : a) scale = std::max(scale, std::fabs(x));
    Mat3 us = u;
    for (int i = 0; i < 3; ++i)
      for (int j = 0; j < 3; ++j) us[3 * i + j] *= s[j];
    EXPECT_LT(max_diff(ref_mul(us, ref_t(v)), a), 1e-12 * std::max(scale, 1e-300) + 1e-300);
    expect_rotation(u, 1e-12);
    expect_rotation(v, 1e-12);
    EXPECT_GE(s[0], 0);
    EXPECT_GE(s[1], 0);
    EXPECT_GE(s[0], s[1] - 1e-12 * scale);
    EXPECT_GE(s[1], std::fabs(s[2]) - 1e-12 * scale);
    if (std::fabs(m::det(a)) > 1e-9 * scale * scale * scale) {
      EXPECT_EQ(s[2] < 0, m::det(a) < 0);
    }
  }
}

double kabsch_cost(const Mat3& r, const std::vector<Vec3>& a, const std::vector<Vec3>& b) {
  double c = 0;
  for (size_t i = 0; i < a.size(); ++i) {
    Vec3 ra = m::mul(r, a[i]);
    for (int k = 0; k < 3; ++k) c += (ra[k] - b[i][k]) * (ra[k] - b[i][k]);
  }
  return c;
}

TEST(Motion, KabschFindsTheRotationAndIsOptimal) {
  std::mt19937 g(3);
  std::normal_distribution<double> n;
  std::vector<Vec3> pelvis = {{m::kRestOffset[1][0], m::kRestOffset[1][1], m::kRestOffset[1][2]},
                              {m::kRestOffset[2][0], m::kRestOffset[2][1], m::kRestOffset[2][2]},
                              {m::kRestOffset[3][0], m::kRestOffset[3][1], m::kRestOffset[3][2]}};
  for (int i = 0; i < 100; ++i) {
    Mat3 r = random_rotation(g);
    std::vector<Vec3> src = pelvis, dst(3);
    if (i % 3 == 1) src[2] = {src[0][0] + src[1][0], src[0][1] + src[1][1], 0};  // coplanar
    if (i % 3 == 2) src = {{n(g), n(g), n(g)}, {n(g), n(g), n(g)}, {n(g), n(g), n(g)}};
    for (int k = 0; k < 3; ++k) dst[k] = m::mul(r, src[k]);
    Mat3 got = m::kabsch(src.data(), dst.data(), 3);
    EXPECT_LT(max_diff(got, r), 1e-9) << "case " << i;
    // With noise, and with mirrored targets: a proper rotation no small turn improves.
    for (auto& d : dst)
      for (double& x : d) x = (i % 2 ? -x : x) + 0.02 * n(g);
    got = m::kabsch(src.data(), dst.data(), 3);
    expect_rotation(got, 1e-12);
    double best = kabsch_cost(got, src, dst);
    for (int axis = 0; axis < 3; ++axis)
      for (double eps : {1e-4, -1e-4}) {
        Mat3 turn = axis == 0 ? rx(eps) : axis == 1 ? ry(eps) : rz(eps);
        EXPECT_LE(best, kabsch_cost(ref_mul(turn, got), src, dst) + 1e-15) << "case " << i;
      }
    for (int k = 0; k < 20; ++k) EXPECT_LE(best, kabsch_cost(random_rotation(g), src, dst) + 1e-15);
  }
}

TEST(Motion, EulerAnglesRoundTripInBothOrders) {
  std::mt19937 g(4);
  for (auto order : {m::EulerOrder::ZYX, m::EulerOrder::YXZ}) {
    const bool zyx = order == m::EulerOrder::ZYX;
    for (int i = 0; i < 200; ++i) {
      Mat3 r = random_rotation(g);
      Vec3 e = m::matrix_to_euler(r, order);
      EXPECT_LT(max_diff(m::euler_to_matrix(e, order), r), 1e-12);
      // The definition: the product of the axis rotations in channel order.
      Mat3 want = zyx ? ref_mul(rz(e[0]), ref_mul(ry(e[1]), rx(e[2])))
                      : ref_mul(ry(e[0]), ref_mul(rx(e[1]), rz(e[2])));
      EXPECT_LT(max_diff(m::euler_to_matrix(e, order), want), 1e-12);
      EXPECT_LE(std::fabs(e[1]), kPi / 2 + 1e-12);
    }
    // Gimbal lock (middle angle +-90 degrees): still exact.
    for (double mid : {kPi / 2, -kPi / 2}) {
      Vec3 e0{0.3, mid, -0.7};
      Mat3 r = m::euler_to_matrix(e0, order);
      EXPECT_LT(max_diff(m::euler_to_matrix(m::matrix_to_euler(r, order), order), r), 1e-12);
    }
  }
}

TEST(Motion, EulerSequencesAreUnwrapped) {
  // A heading turning three full turns about Y with a small tilt: YXZ's first angle keeps
  // growing; in both orders no step is larger than the motion's own.
  for (auto order : {m::EulerOrder::ZYX, m::EulerOrder::YXZ}) {
    Vec3 prev{};
    double biggest = 0;
    for (int t = 0; t <= 600; ++t) {
      double a = 6 * kPi * t / 600;
      Mat3 r = ref_mul(ry(a), ref_mul(rx(0.2), rz(0.1 * std::sin(a))));
      Vec3 e = m::matrix_to_euler(r, order, t ? &prev : nullptr);
      EXPECT_LT(max_diff(m::euler_to_matrix(e, order), r), 1e-12);
      if (t) biggest = std::max(biggest, max_diff(e, prev));
      if (order == m::EulerOrder::YXZ && t) {
        EXPECT_GT(e[0], prev[0]);
      }
      prev = e;
    }
    if (order == m::EulerOrder::YXZ) {
      EXPECT_NEAR(prev[0], 6 * kPi, 1e-9);
    }
    // ZYX passes near its lock twice a turn (the heading at +-90 degrees), where the outer
    // angles swing fast, but never by a full turn.
    EXPECT_LT(biggest, order == m::EulerOrder::YXZ ? 0.05 : kPi) << int(order);
  }
  // A single channel spinning past 180 degrees continues past it.
  Vec3 prev{};
  for (int t = 0; t <= 100; ++t) {
    Mat3 r = rx(4.0 * t / 100);
    Vec3 e = m::matrix_to_euler(r, m::EulerOrder::ZYX, t ? &prev : nullptr);
    EXPECT_NEAR(e[2], 4.0 * t / 100, 1e-9);
    prev = e;
  }
}

TEST(Motion, AxisAngleRoundTrip) {
  std::mt19937 g(5);
  std::vector<Mat3> cases;
  for (int i = 0; i < 200; ++i) cases.push_back(random_rotation(g));
  cases.push_back(m::identity());
  cases.push_back(rx(kPi));
  cases.push_back(ref_mul(ry(0.3), ref_mul(rz(kPi - 1e-9), ry(-0.3))));
  cases.push_back(rz(1e-9));
  for (const Mat3& r : cases) {
    Vec3 aa = m::matrix_to_axis_angle(r);
    EXPECT_LE(std::sqrt(aa[0] * aa[0] + aa[1] * aa[1] + aa[2] * aa[2]), kPi + 1e-12);
    EXPECT_LT(max_diff(m::axis_angle_to_matrix(aa), r), 1e-12);
  }
  EXPECT_LT(max_diff(m::matrix_to_axis_angle(rx(kPi / 2)), Vec3{kPi / 2, 0, 0}), 1e-12);
  EXPECT_LT(max_diff(m::matrix_to_axis_angle(rz(-0.5)), Vec3{0, 0, -0.5}), 1e-12);
  EXPECT_LT(max_diff(m::axis_angle_to_matrix({0, 0.7, 0}), ry(0.7)), 1e-15);
}

TEST(Motion, SkeletonTable) {
  for (int j = 1; j < m::kJoints; ++j) EXPECT_LT(m::kParent[j], j);  // parents first
  EXPECT_EQ(m::kParent[0], -1);
  EXPECT_STREQ(m::kJointName[15], "head");
  EXPECT_STREQ(m::kJointName[21], "right_wrist");
  EXPECT_DOUBLE_EQ(m::kRestOffset[0][1], -0.223333);
  // SMPL's left is +X: every left joint's offset points the other way from its right twin's.
  for (auto [l, r] : {std::pair{1, 2}, {13, 14}, {16, 17}, {18, 19}, {20, 21}}) {
    EXPECT_GT(m::kRestOffset[l][0], 0) << m::kJointName[l];
    EXPECT_LT(m::kRestOffset[r][0], 0) << m::kJointName[r];
  }
}

// The solve on motion synthesized from known rotations: local rotations, the pelvis's
// rotation (Kabsch), bone lengths (person 2 has 8 % longer bones) and positions by FK.
TEST(Motion, AnimateRecoversSynthesizedMotion) {
  tmo::test::SynthMotion s = tmo::test::synth_motion(90);
  for (int p = 0; p < 2; ++p) {
    m::Animation a = m::animate(s.motion.data(), s.T, p);
    ASSERT_EQ(a.frames, s.T);
    double rot_err = 0, pos_err = 0, off_err = 0;
    for (int j = 1; j < m::kJoints; ++j)
      off_err = std::max(off_err, max_diff(a.offsets[j], s.offsets[p][j]));
    for (int64_t t = 0; t < s.T; ++t) {
      auto q = m::forward_kinematics(a, t);
      for (int j = 0; j < m::kJoints; ++j) {
        rot_err =
            std::max(rot_err, max_diff(a.rot[size_t(t * 22 + j)], s.rot[p][size_t(t * 22 + j)]));
        pos_err = std::max(pos_err, max_diff(q[j], s.pos[p][size_t(t * 22 + j)]));
      }
    }
    EXPECT_LT(off_err, 1e-6) << "person " << p;
    EXPECT_LT(rot_err, 1e-5) << "person " << p;
    EXPECT_LT(pos_err, 1e-5) << "person " << p;
    // The template's lengths instead: person 2's offsets are the template's, not its own.
    m::AnimateOptions keep;
    keep.template_lengths = true;
    m::Animation b = m::animate(s.motion.data(), s.T, p, keep);
    for (int j = 0; j < m::kJoints; ++j)
      EXPECT_LT(max_diff(b.offsets[j],
                         {m::kRestOffset[j][0], m::kRestOffset[j][1], m::kRestOffset[j][2]}),
                1e-15);
    if (p == 1) {
      EXPECT_GT(max_diff(b.offsets[4], a.offsets[4]), 0.02);
    }
  }
}

TEST(Motion, FootLockPinsFeetInContact) {
  tmo::test::SynthMotion s = tmo::test::synth_motion(60, false);
  // Person 1's left ankle in contact on frames 10..29 (it slides there: the leg sways), its
  // left foot on 20..39; the right leg never.
  for (int64_t t = 0; t < s.T; ++t) {
    float* c = &s.motion[size_t((t * 2 + 0) * 262 + 258)];
    c[0] = (t >= 10 && t < 30) ? 0.9f : 0.1f;
    c[1] = (t >= 20 && t < 40) ? 0.8f : 0.2f;
    c[2] = c[3] = 0;
  }
  m::Animation plain = m::animate(s.motion.data(), s.T, 0);
  m::AnimateOptions opt;
  opt.foot_lock = true;
  m::Animation a = m::animate(s.motion.data(), s.T, 0, opt);
  auto q10 = m::forward_kinematics(a, 10), q20 = m::forward_kinematics(a, 20);
  double slide_before = 0, slide_after = 0, toe_after = 0;
  for (int64_t t = 0; t < s.T; ++t) {
    auto q = m::forward_kinematics(a, t), q0 = m::forward_kinematics(plain, t);
    if (t >= 10 && t < 30) {
      slide_after = std::max(slide_after, max_diff(q[7], q10[7]));
      slide_before = std::max(slide_before, max_diff(q0[7], m::forward_kinematics(plain, 10)[7]));
    }
    if (t >= 20 && t < 40) toe_after = std::max(toe_after, max_diff(q[10], q20[10]));
    for (int j = 0; j < m::kJoints; ++j) {
      bool leg = j == 1 || j == 4 || j == 7;
      // Joints off the left leg, and frames without contact, are untouched.
      if (!leg || t < 10 || t >= 40) {
        EXPECT_EQ(a.rot[size_t(t * 22 + j)], plain.rot[size_t(t * 22 + j)]) << t << " " << j;
      }
    }
    EXPECT_EQ(q[0], q0[0]);
  }
  EXPECT_GT(slide_before, 0.01);  // the test means something: the ankle did slide
  EXPECT_LT(slide_after, 1e-9);
  EXPECT_LT(toe_after, 1e-9);
  // Walking with the contacts of the feet's heights, pins often out of reach: the legs stretch
  // towards them and every rotation stays a rotation.
  tmo::test::SynthMotion w = tmo::test::synth_motion(60);
  for (int p = 0; p < 2; ++p) {
    m::Animation b = m::animate(w.motion.data(), w.T, p, opt);
    for (const Mat3& r : b.rot) {
      for (double x : r) ASSERT_TRUE(std::isfinite(x));
      expect_rotation(r, 1e-9);
    }
  }
}

TEST(Motion, NonFiniteMotionIsRefused) {
  tmo::test::SynthMotion s = tmo::test::synth_motion(5);
  s.motion[size_t((3 * 2 + 1) * 262 + 140)] = std::numeric_limits<float>::quiet_NaN();
  try {
    m::animate(s.motion.data(), s.T, 0);
    FAIL() << "no error";
  } catch (const tmo::Error& e) {
    EXPECT_TRUE(std::regex_search(e.what(), std::regex("feature 140 of person 2 at frame 3")))
        << e.what();
  }
  EXPECT_THROW(m::bvh_file(s.motion.data(), s.T, 1), tmo::Error);
  EXPECT_THROW(m::smpl_npz(s.motion.data(), s.T, 0), tmo::Error);
  EXPECT_THROW(m::animate(s.motion.data(), 0, 0), tmo::Error);
}

TEST(Motion, BvhTextLayout) {
  tmo::test::SynthMotion s = tmo::test::synth_motion(7);
  std::string b = m::bvh_file(s.motion.data(), s.T, 0);
  auto count = [&](const std::string& re) {
    std::regex r(re);
    return std::distance(std::sregex_iterator(b.begin(), b.end(), r), std::sregex_iterator());
  };
  EXPECT_EQ(count("\\bROOT pelvis\\n"), 1);
  EXPECT_EQ(count("\\bJOINT \\w+\\n"), 21);
  EXPECT_EQ(count("End Site"), 5);  // feet, head, wrists
  EXPECT_EQ(count("CHANNELS 6 Xposition Yposition Zposition Yrotation Xrotation Zrotation"), 1);
  EXPECT_EQ(count("CHANNELS 3 "), 21);
  EXPECT_NE(b.find("MOTION\nFrames: 7\nFrame Time: 0.03333333\n"), std::string::npos);
  size_t body = b.find("Frame Time:");
  body = b.find('\n', body) + 1;
  int lines = 0;
  for (size_t p = body; p < b.size(); p = b.find('\n', p) + 1) {
    std::string line = b.substr(p, b.find('\n', p) - p);
    std::istringstream in(line);
    int n = 0;
    for (double v; in >> v;) ++n;
    EXPECT_EQ(n, 3 + 3 * 22);
    ++lines;
  }
  EXPECT_EQ(lines, 7);
  // The hierarchy's order is the channels' order: depth first, children by index.
  const auto& o = m::bvh_joint_order();
  EXPECT_EQ(o[0], 0);
  EXPECT_EQ(o[1], 1);
  EXPECT_EQ(o[4], 10);
  EXPECT_EQ(o[21], 21);
}

TEST(Motion, NpyBytesAndNpzContainer) {
  // npy_bytes round-trips through the reader; write_npy still writes the same bytes.
  std::vector<float> v = {1, -2.5f, 3, 4, 5, 6};
  std::vector<uint8_t> b = tmo::npy_bytes(v.data(), 4, "<f4", {2, 3});
  tmo::NpyArray a = tmo::parse_npy(b.data(), b.size(), "x");
  EXPECT_EQ(a.shape, (std::vector<int64_t>{2, 3}));
  EXPECT_EQ(a.f32, v);
  EXPECT_EQ(b.size() % 64, 24u);  // a 64-byte aligned header, then 24 bytes of data
  std::string path = tmo::test::temp_dir() + "/x.npy";
  tmo::write_npy(path, v.data(), {2, 3});
  EXPECT_EQ(tmo::read_file(path), b);
  double one = 1;
  std::vector<uint8_t> sc = tmo::npy_bytes(&one, 8, "<f8", {});
  EXPECT_NE(std::string(sc.begin(), sc.end()).find("'shape': (), }"), std::string::npos);
  // The ZIP: local headers at the offsets the central directory names, stored sizes, CRCs.
  std::vector<uint8_t> z = tmo::npz_bytes({{"a.npy", b}, {"b.npy", sc}});
  auto u32 = [&](size_t p) {
    return uint32_t(z[p]) | uint32_t(z[p + 1]) << 8 | uint32_t(z[p + 2]) << 16 |
           uint32_t(z[p + 3]) << 24;
  };
  ASSERT_GE(z.size(), 22u);
  size_t end = z.size() - 22;
  EXPECT_EQ(u32(end), 0x06054b50u);
  EXPECT_EQ(z[end + 10], 2);  // two entries
  size_t dir = u32(end + 16);
  EXPECT_EQ(u32(dir), 0x02014b50u);
  EXPECT_EQ(u32(0), 0x04034b50u);
  EXPECT_EQ(u32(18), b.size());  // compressed size = size: stored
  EXPECT_EQ(u32(14), uint32_t(crc32(0L, b.data(), uInt(b.size()))));  // zlib's CRC-32 agrees
  std::vector<uint8_t> nine =
      tmo::npz_bytes({{"x", {'1', '2', '3', '4', '5', '6', '7', '8', '9'}}});
  EXPECT_EQ(uint32_t(nine[14]) | uint32_t(nine[15]) << 8 | uint32_t(nine[16]) << 16 |
                uint32_t(nine[17]) << 24,
            0xcbf43926u);  // the CRC-32 check value
  EXPECT_EQ(std::string(z.begin() + 30, z.begin() + 35), "a.npy");
  EXPECT_TRUE(std::equal(b.begin(), b.end(), z.begin() + 35));
}

}  // namespace
