#pragma once
// Bit masks over float rows (one bit per value, bit i of word i / 64), the layout
// of a 1-bit PackedBits row. The CPU level's kernels (kernel_table.h) turn 8 or 16
// comparisons into one mask; the portable level's scalar loops are the reference.

#include <cstdint>

#include "core/nn/internal/kernel_table.h"

namespace nanotune::nn {

// mask bit i = (values[i] > 0), for i < count. Words must be zeroed past the data.
inline void PackPositive(const float* values, int64_t count, uint64_t* mask) {
  Kernels().pack_positive(values, count, mask);
}

// out[i] = mask bit i ? in[i] * scale : 0, for i < count (out may alias in).
inline void ApplyMask(const uint64_t* mask, const float* in, float scale, int64_t count, float* out) {
  Kernels().apply_mask(mask, in, scale, count, out);
}

}  // namespace nanotune::nn
