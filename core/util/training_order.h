#pragma once
// The order in which every trainer (float, and the integer GAP8 one in quant/) visits
// its items, and the seed of each training step's batch: integer arithmetic only, so
// the integer library shares them with the float path instead of copying them.

#include <cstdint>
#include <random>
#include <utility>
#include <vector>

#include "core/util/mix64.h"

namespace nanotune {

// The seed of the batch at training step `step` (Objective::MakeBatch's in core/train).
inline uint64_t BatchSeed(uint64_t seed, uint64_t step) { return seed ^ (step * 0xD1B54A32D192ED03ull + 1); }

// The item order of one epoch: 0..items-1, shuffled by (seed, epoch) when asked.
// Fisher-Yates with our own index draw: std::shuffle's use of the engine is
// library-specific, this is the same everywhere. Inline and integer only, so that a
// caller in the integer library holds its own copy (the no-float checks disassemble it).
inline std::vector<int64_t> EpochOrder(int64_t items, uint64_t seed, int epoch, bool shuffle) {
  std::vector<int64_t> order(items);
  for (int64_t i = 0; i < items; ++i) order[i] = i;
  if (!shuffle) return order;
  std::mt19937_64 rng(MixSeed(seed, static_cast<uint64_t>(epoch)));
  for (int64_t i = items - 1; i > 0; --i) {
    const int64_t j = static_cast<int64_t>(rng() % static_cast<uint64_t>(i + 1));
    std::swap(order[i], order[j]);
  }
  return order;
}

}  // namespace nanotune
