// The documented seeded noise generator: SplitMix64 seeds xoshiro256**, whose 53-bit
// uniforms feed the Box-Muller transform (two normals per pair of uniforms). The same seed
// gives the same numbers on every machine and thread count.
#pragma once
#include <cstdint>
#include <cmath>

namespace tmo::diff {

class Rng {
 public:
  explicit Rng(uint64_t seed) {
    uint64_t z = seed;
    for (auto& s : s_) s = splitmix(z);
  }
  uint64_t next() {
    const uint64_t r = rotl(s_[1] * 5, 7) * 9, t = s_[1] << 17;
    s_[2] ^= s_[0];
    s_[3] ^= s_[1];
    s_[1] ^= s_[2];
    s_[0] ^= s_[3];
    s_[2] ^= t;
    s_[3] = rotl(s_[3], 45);
    return r;
  }
  double uniform() { return double(next() >> 11) * 0x1.0p-53; }  // [0, 1)
  // Standard normals, n of them, into dst.
  void normal(float* dst, int64_t n) {
    for (int64_t i = 0; i < n; i += 2) {
      double u1 = 1.0 - uniform(), u2 = uniform();  // u1 in (0, 1]
      double r = std::sqrt(-2.0 * std::log(u1)), th = 2.0 * M_PI * u2;
      dst[i] = float(r * std::cos(th));
      if (i + 1 < n) dst[i + 1] = float(r * std::sin(th));
    }
  }

 private:
  static uint64_t splitmix(uint64_t& z) {
    uint64_t r = (z += 0x9e3779b97f4a7c15ull);
    r = (r ^ (r >> 30)) * 0xbf58476d1ce4e5b9ull;
    r = (r ^ (r >> 27)) * 0x94d049bb133111ebull;
    return r ^ (r >> 31);
  }
  static uint64_t rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  uint64_t s_[4];
};

}  // namespace tmo::diff
