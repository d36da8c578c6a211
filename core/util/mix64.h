#pragma once
// The one 64-bit mixing function of the project (the SplitMix64 finaliser): derives
// independent seeds and counter-based random bits (simulator streams, augmentation
// seeds, dropout masks) from a seed and an index, with no shared state between threads.

#include <cstdint>

namespace nanotune {

inline uint64_t Mix64(uint64_t z) {
  z += 0x9e3779b97f4a7c15ULL;
  z = (z ^ (z >> 30)) * 0xbf58476d1ce4e5b9ULL;
  z = (z ^ (z >> 27)) * 0x94d049bb133111ebULL;
  return z ^ (z >> 31);
}

// An independent seed for item `index` of a stream seeded with `seed` (the SplitMix64
// sequence: Mix64 of the seed advanced `index` steps).
inline uint64_t MixSeed(uint64_t seed, uint64_t index) { return Mix64(seed + 0x9e3779b97f4a7c15ULL * index); }

}  // namespace nanotune
