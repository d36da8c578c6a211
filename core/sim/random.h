#pragma once
// Bit-reproducible random numbers for the simulator. The distributions are
// implemented here (not std::normal_distribution) so that a seed gives the same
// flight on every standard library, and so that sub-seeds can be derived from a
// flight seed and a tag (room, subject, frame index, ...) without sharing state
// between threads.

#include <cmath>
#include <cstdint>
#include <string_view>

#include "core/util/mix64.h"

namespace nanotune::sim {

using nanotune::Mix64;

// A seed for one purpose (`tag`) and one index, derived from a parent seed.
inline uint64_t DeriveSeed(uint64_t seed, std::string_view tag, uint64_t index = 0) {
  uint64_t h = 0xcbf29ce484222325ULL;  // FNV-1a over the tag
  for (char c : tag) h = (h ^ static_cast<unsigned char>(c)) * 0x100000001b3ULL;
  return Mix64(Mix64(seed ^ h) + index);
}

// xoshiro256** with explicit uniform and normal draws.
class Rng {
 public:
  explicit Rng(uint64_t seed) {
    for (auto& word : state_) {
      seed = Mix64(seed);
      word = seed;
    }
  }

  uint64_t Next() {
    const uint64_t result = Rotl(state_[1] * 5, 7) * 9;
    const uint64_t t = state_[1] << 17;
    state_[2] ^= state_[0];
    state_[3] ^= state_[1];
    state_[1] ^= state_[2];
    state_[0] ^= state_[3];
    state_[2] ^= t;
    state_[3] = Rotl(state_[3], 45);
    return result;
  }

  // Uniform in [0, 1).
  double Uniform() { return static_cast<double>(Next() >> 11) * 0x1.0p-53; }
  double Uniform(double lo, double hi) { return lo + (hi - lo) * Uniform(); }
  // Uniform integer in [lo, hi].
  int UniformInt(int lo, int hi) {
    return lo + static_cast<int>(Uniform() * static_cast<double>(hi - lo + 1));
  }
  bool Bernoulli(double p) { return Uniform() < p; }

  // Standard normal by Box-Muller (one value per call; simple and exact).
  double Normal() {
    const double u1 = 1.0 - Uniform();  // (0, 1]
    const double u2 = Uniform();
    return std::sqrt(-2.0 * std::log(u1)) * std::cos(2.0 * M_PI * u2);
  }
  double Normal(double mean, double stddev) { return mean + stddev * Normal(); }

  // A cheap approximately normal value (Irwin-Hall of four 16-bit uniforms,
  // variance scaled to 1) for per-pixel sensor noise, where speed matters more
  // than the tails.
  float FastNormal() {
    const uint64_t bits = Next();
    const float sum = static_cast<float>((bits & 0xffff) + ((bits >> 16) & 0xffff) +
                                         ((bits >> 32) & 0xffff) + (bits >> 48));
    constexpr float kMean = 2.0f * 65535.0f;
    constexpr float kScale = 1.7320508f / 65535.0f;  // sqrt(12 / 4) per unit range
    return (sum - kMean) * kScale;
  }

 private:
  static uint64_t Rotl(uint64_t x, int k) { return (x << k) | (x >> (64 - k)); }
  uint64_t state_[4];
};

}  // namespace nanotune::sim
