#pragma once
// Output rows of a 2x2 / stride-2 max-pool whose windows tile the input, on the CPU
// level's vector kernels (kernel_table.h) or on scalar loops where the level has none. MaxPool2d
// runs its 2x2 windows on these, and so does the batch norm that fuses ReLU and the
// pool (BatchNorm2d::set_fused_max_pool). The first maximum of a window wins, as in
// PyTorch; argmax codes are kh * 2 + kw, 2 bits each.

#include "core/nn/internal/kernel_table.h"
#include "core/nn/internal/packed_bits.h"

namespace nanotune::nn {

inline constexpr int kMaxPoolRow = 512;  // longest output row these functions take

// out[k] = the maximum of window k of input rows r0 and r1 (2 * outputs values each);
// its code goes to `indices` unless that is null.
void MaxPool2x2Row(const KernelTable& kernels, const float* r0, const float* r1, int outputs, float* out,
                   PackedBits::Writer* indices);

// The same windows over v = x * scale + shift: out[k] = window k's largest v (not
// clamped) and x_at_max[k] = the x it came from (unless null); its code goes to
// `indices` unless that is null.
void AffineMaxPool2x2Row(const KernelTable& kernels, const float* r0, const float* r1, float scale, float shift,
                         int outputs, float* out, float* x_at_max, PackedBits::Writer* indices);

// The backward of a row: g[k] goes to window k's argmax (the next codes of
// `indices`) in rows r0 and r1, zero to the window's other values.
void MaxPool2x2RowBackward(const KernelTable& kernels, PackedBits::Reader* indices, const float* g, int outputs,
                           float* r0, float* r1);

}  // namespace nanotune::nn
