// Portable, seeded randomness for simulations and noise: the same seed gives the same
// numbers with any compiler and standard library (std::normal_distribution does not).
#ifndef RATSLAM_DATASET_RANDOM_H_
#define RATSLAM_DATASET_RANDOM_H_

#include <algorithm>
#include <cmath>
#include <cstdint>

#include "core/angles.h"

namespace ratslam::dataset {

// SplitMix64's finaliser.
inline uint64_t Mix(uint64_t x) {
  x += 0x9e3779b97f4a7c15ULL;
  x = (x ^ (x >> 30)) * 0xbf58476d1ce4e5b9ULL;
  x = (x ^ (x >> 27)) * 0x94d049bb133111ebULL;
  return x ^ (x >> 31);
}

inline uint64_t Hash(uint64_t a, uint64_t b, uint64_t c = 0, uint64_t d = 0) {
  return Mix(Mix(Mix(Mix(a) ^ b) ^ c) ^ d);
}

// Uniform in [0, 1) from a hash.
inline double Unit(uint64_t h) { return static_cast<double>(h >> 11) * 0x1.0p-53; }

class Random {
 public:
  explicit Random(uint64_t seed) : state_(seed) {}
  double Uniform() { return Unit(Mix(state_++)); }
  double Gaussian() {  // Box-Muller
    const double u1 = std::max(Uniform(), 1e-300);
    const double u2 = Uniform();
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(kTwoPi * u2);
  }

 private:
  uint64_t state_;
};

}  // namespace ratslam::dataset

#endif  // RATSLAM_DATASET_RANDOM_H_
