// What users get out of a sample: denormalized motion, joint positions, and a self-contained
// HTML page that plays both skeletons in 3-D.
#pragma once
#include <cstdint>
#include <string>
#include <vector>

namespace tmo::cli {

// x (B, T, 2, 262) normalized -> x * std + mean per person, in place.
void denormalize(std::vector<float>& x, const std::vector<float>& mean,
                 const std::vector<float>& std);
// (x - mean) / std per person, in place.
void normalize(std::vector<float>& x, const std::vector<float>& mean,
               const std::vector<float>& std);
// Joint positions (B, 2, T, 22, 3) from denormalized (B, T, 2, 262) motion (its first 66 floats).
std::vector<float> joints(const std::vector<float>& motion, int64_t B, int64_t T);
// Temporal Gaussian smoothing of joints (T, 22, 3) per person, sigma in frames, edge mode
// "nearest" (as the official viewer does before drawing).
std::vector<float> smooth_joints(const std::vector<float>& j, int64_t T, double sigma);
// One HTML file: joints of pair `b` (of B), the prompt as title, orbit / play / slider /
// smoothing toggle. fps: 30 (InterHuman).
std::string viewer_html(const std::vector<float>& joints, int64_t B, int64_t T, int64_t b,
                        const std::string& title);

}  // namespace tmo::cli
