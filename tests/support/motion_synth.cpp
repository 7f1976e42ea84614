#include "support/motion_synth.h"

#include <cmath>

#include "graph/npy.h"

namespace tmo::test {

M3 mat_mul(const M3& a, const M3& b) {
  M3 r{};
  for (int i = 0; i < 3; ++i)
    for (int j = 0; j < 3; ++j)
      for (int k = 0; k < 3; ++k) r[3 * i + j] += a[3 * i + k] * b[3 * k + j];
  return r;
}

namespace {

const double kPi = 3.14159265358979323846;
// SMPL's first 22 joints: parents and the neutral template's rest offsets (docs/motion-format.md).
const int kPar[22] = {-1, 0, 0, 0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 9, 9, 12, 13, 14, 16, 17, 18, 19};
const double kRest[22][3] = {{-0.001795, -0.223333, 0.028219},  {0.069520, -0.091406, -0.006815},
                             {-0.067670, -0.090522, -0.004320}, {-0.002533, 0.108963, -0.026696},
                             {0.034277, -0.375199, -0.004496},  {-0.038290, -0.382569, -0.008850},
                             {0.005487, 0.135180, 0.001092},    {-0.013596, -0.397961, -0.043693},
                             {0.015774, -0.398415, -0.042312},  {0.001457, 0.052922, 0.025425},
                             {0.026358, -0.055791, 0.119288},   {-0.025372, -0.048144, 0.123348},
                             {-0.002778, 0.213870, -0.042857},  {0.078845, 0.121749, -0.034090},
                             {-0.081759, 0.118833, -0.038615},  {0.005152, 0.064970, 0.051349},
                             {0.090977, 0.030469, -0.008868},   {-0.096012, 0.032551, -0.009143},
                             {0.259612, -0.012772, -0.027456},  {-0.253742, -0.013329, -0.021401},
                             {0.249234, 0.008986, -0.001171},   {-0.255298, 0.007772, -0.005559}};

V3 mv(const M3& a, const V3& v) {
  V3 r{};
  for (int i = 0; i < 3; ++i)
    for (int k = 0; k < 3; ++k) r[i] += a[3 * i + k] * v[k];
  return r;
}
// Rotation by `angle` about the unit `axis` (Rodrigues).
M3 rot(V3 axis, double angle) {
  double n = std::sqrt(axis[0] * axis[0] + axis[1] * axis[1] + axis[2] * axis[2]);
  for (double& x : axis) x /= n;
  double c = std::cos(angle), s = std::sin(angle), t = 1 - c;
  auto [x, y, z] = axis;
  return {t * x * x + c,     t * x * y - s * z, t * x * z + s * y, t * x * y + s * z, t * y * y + c,
          t * y * z - s * x, t * x * z - s * y, t * y * z + s * x, t * z * z + c};
}
M3 rx(double a) { return rot({1, 0, 0}, a); }
M3 ry(double a) { return rot({0, 1, 0}, a); }
M3 rz(double a) { return rot({0, 0, 1}, a); }

// Local rotations of a walk at gait phase `ph` (radians), with a slow generic wobble on every
// joint (all three axes move, so every Euler channel is exercised).
M3 local(int j, double ph, double t, int person, double k) {
  const double L = (j % 3 == 1) ? 1 : -1;  // a crude left / right sign for the limbs
  M3 r;
  switch (j) {
    case 1:
    case 2:  // hips: flexion about x, opposite phases
      r = rx(-0.45 * k * std::sin(ph + (j == 1 ? 0 : kPi)));
      break;
    case 4:
    case 5:  // knees: bend only backwards
      r = rx(0.5 + 0.45 * k * std::sin(ph + (j == 4 ? 0.6 : 0.6 + kPi)));
      break;
    case 7:
    case 8:
      r = rx(-0.15 * k * std::sin(ph + (j == 7 ? 1.0 : 1.0 + kPi)));
      break;
    case 16:
    case 17:  // shoulders: arms down, swinging against the legs
      r = mat_mul(rz(j == 16 ? -1.2 : 1.2), rx(0.35 * k * std::sin(ph + (j == 16 ? kPi : 0))));
      break;
    case 18:
    case 19:
      r = ry(L * 0.3 + 0.2 * k * std::sin(ph));
      break;
    default:
      r = rx(0.05 * std::sin(ph + j));
  }
  double w = (0.12 + 0.02 * person) * (k < 1 ? 0.3 : 1.0);
  M3 wob = rot({std::sin(1.3 * j + 0.2), std::cos(0.7 * j), std::sin(2.1 * j + 1.0)},
               w * std::sin(1.7 * t + 0.5 * j));
  return mat_mul(r, wob);
}

}  // namespace

SynthMotion synth_motion(int64_t T, bool walking) {
  const double k = walking ? 1.0 : 0.15;
  SynthMotion s;
  s.T = T;
  s.motion.assign(size_t(T * 2 * 262), 0.f);
  for (int p = 0; p < 2; ++p) {
    const double bone = p == 0 ? 1.0 : 1.08;
    s.offsets[p][0] = {kRest[0][0], kRest[0][1], kRest[0][2]};
    for (int j = 1; j < 22; ++j)
      s.offsets[p][j] = {kRest[j][0] * bone, kRest[j][1] * bone, kRest[j][2] * bone};
    s.rot[p].resize(size_t(T * 22));
    s.pos[p].resize(size_t(T * 22));
    for (int64_t f = 0; f < T; ++f) {
      const double t = double(f) / 30.0, ph = 2 * kPi * 1.1 * t;
      M3* r = &s.rot[p][size_t(f * 22)];
      V3 root;
      if (!walking) {
        root = {1.2 * p - 0.6, 0.9 + 0.08 * p, 0.0};
        r[0] = ry(p ? -kPi / 2 : kPi / 2);  // facing each other
      } else if (p == 0) {  // a circle of radius 1.5 m at 1.6 rad/s: more than a full turn in 4 s
        double a = 1.6 * t;
        root = {1.5 * std::sin(a), 0.92 + 0.02 * std::cos(2 * ph), 1.5 * std::cos(a)};
        // facing the tangent (+Z rotated by the heading a + 90 degrees about Y), leaning in
        r[0] = mat_mul(ry(a + kPi / 2), mat_mul(rz(0.08), rx(0.05 * std::sin(ph))));
      } else {  // a straight line along +X at 1 m/s, facing +X
        root = {-2.0 + t, 1.0 + 0.02 * std::cos(2 * ph), 2.0};
        r[0] = mat_mul(ry(kPi / 2), rx(0.06 + 0.04 * std::sin(ph)));
      }
      for (int j = 1; j < 22; ++j) r[j] = local(j, ph + p, t, p, k);
      // Forward kinematics: p_j = p_parent + G_parent offset_j, G_j = G_parent R_j.
      std::array<M3, 22> g;
      V3* q = &s.pos[p][size_t(f * 22)];
      q[0] = root;
      g[0] = r[0];
      for (int j = 1; j < 22; ++j) {
        V3 o = mv(g[kPar[j]], s.offsets[p][j]);
        for (int c = 0; c < 3; ++c) q[j][c] = q[kPar[j]][c] + o[c];
        g[j] = mat_mul(g[kPar[j]], r[j]);
      }
    }
    // The 262 features (docs/motion-format.md).
    for (int64_t f = 0; f < T; ++f) {
      float* x = &s.motion[size_t((f * 2 + p) * 262)];
      const V3* q = &s.pos[p][size_t(f * 22)];
      const V3* qn = &s.pos[p][size_t(std::min(f + 1, T - 1) * 22)];
      for (int j = 0; j < 22; ++j)
        for (int c = 0; c < 3; ++c) {
          x[3 * j + c] = float(q[j][c]);
          x[66 + 3 * j + c] = float(qn[j][c] - q[j][c]);
        }
      for (int j = 1; j < 22; ++j) {  // [R00, R01, R10, R11, R20, R21]
        const M3& m = s.rot[p][size_t(f * 22 + j)];
        const double d6[6] = {m[0], m[1], m[3], m[4], m[6], m[7]};
        for (int k = 0; k < 6; ++k) x[132 + 6 * (j - 1) + k] = float(d6[k]);
      }
      const int feet[4] = {7, 10, 8, 11};
      for (int k = 0; k < 4; ++k) x[258 + k] = q[feet[k]][1] < 0.06 ? 1.f : 0.f;
    }
  }
  return s;
}

void write_expected(const SynthMotion& s, const std::string& dir) {
  const int64_t T = s.T;
  std::vector<double> off, pos, rot;
  for (int p = 0; p < 2; ++p) {
    for (const V3& o : s.offsets[p]) off.insert(off.end(), o.begin(), o.end());
    for (const V3& q : s.pos[p]) pos.insert(pos.end(), q.begin(), q.end());
    for (const M3& r : s.rot[p]) rot.insert(rot.end(), r.begin(), r.end());
  }
  auto put = [&](const char* name, const std::vector<double>& v, std::vector<int64_t> shape) {
    std::vector<uint8_t> b = npy_bytes(v.data(), 8, "<f8", shape);
    write_file_atomic(dir + "/" + name, b.data(), b.size());
  };
  put("expected_offsets.npy", off, {2, 22, 3});
  put("expected_positions.npy", pos, {2, T, 22, 3});
  put("expected_rotations.npy", rot, {2, T, 22, 3, 3});
}

}  // namespace tmo::test
