// Motion that means something, for the export tests: two people walking (one on a circle,
// turning more than a full turn; one on a straight line, with 8 % longer bones), made from
// known rotations by forward kinematics on the SMPL template and encoded into the 262
// features exactly as docs/motion-format.md says. Everything here is computed without the
// library's rotation code (its own Rodrigues, FK and 6-D encoding), so that tests compare
// two independent paths.
#pragma once
#include <array>
#include <cstdint>
#include <string>
#include <vector>

namespace tmo::test {

using V3 = std::array<double, 3>;
using M3 = std::array<double, 9>;  // row-major

// a b: the plain triple loop (the reference product of the motion tests too).
M3 mat_mul(const M3& a, const M3& b);

struct SynthMotion {
  int64_t T = 0;
  std::vector<float> motion;                  // (T, 2, 262), denormalized
  std::array<std::array<V3, 22>, 2> offsets;  // per person; [0] the rest pelvis, [j] bones
  std::array<std::vector<M3>, 2> rot;         // (T * 22): [0] the pelvis's global, others local
  std::array<std::vector<V3>, 2> pos;         // (T * 22) joint positions in the world
};

// contacts: 1 where a foot joint (7, 10, 8, 11) is below 6 cm, else 0. walking = false: both
// stand in place, swaying gently (limb swings scaled by 0.15, knees kept bent).
SynthMotion synth_motion(int64_t T, bool walking = true);

// Writes the expected values for tests/export_check.py into `dir`: expected_offsets.npy
// (2, 22, 3), expected_positions.npy (2, T, 22, 3), expected_rotations.npy (2, T, 22, 3, 3),
// float64.
void write_expected(const SynthMotion& s, const std::string& dir);

}  // namespace tmo::test
