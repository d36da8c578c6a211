#include "core/nn/internal/pool_rows.h"

#include <algorithm>
#include <cassert>
#include <cstdint>

namespace nanotune::nn {
namespace {

// The first maximum of a window's four values (a b / c d) and its code.
struct WindowMax {
  float value;
  int code;
};
WindowMax FirstMax(float a, float b, float c, float d) {
  const float top = b > a ? b : a, bottom = d > c ? d : c;
  const int top_code = b > a ? 1 : 0, bottom_code = d > c ? 3 : 2;
  return bottom > top ? WindowMax{bottom, bottom_code} : WindowMax{top, top_code};
}

// The codes of `outputs` windows, 16 to a word, to `indices`.
void PutCodes(const uint32_t* codes, int outputs, PackedBits::Writer* indices) {
  for (int o = 0; o < outputs; o += 16) indices->PutMany(codes[o / 16], std::min(16, outputs - o));
}

}  // namespace

void MaxPool2x2Row(const KernelTable& kernels, const float* r0, const float* r1, int outputs, float* out,
                   PackedBits::Writer* indices) {
  assert(outputs <= kMaxPoolRow);
  if (kernels.pool_vector == 0) {
    for (int k = 0; k < outputs; ++k) {
      const WindowMax max = FirstMax(r0[2 * k], r0[2 * k + 1], r1[2 * k], r1[2 * k + 1]);
      out[k] = max.value;
      if (indices != nullptr) indices->Put(max.code);
    }
    return;
  }
  uint32_t codes[kMaxPoolRow / 16];
  kernels.max_pool_2x2(r0, r1, outputs, out, codes);
  if (indices != nullptr) PutCodes(codes, outputs, indices);
}

void AffineMaxPool2x2Row(const KernelTable& kernels, const float* r0, const float* r1, float scale, float shift,
                         int outputs, float* out, float* x_at_max, PackedBits::Writer* indices) {
  assert(outputs <= kMaxPoolRow);
  alignas(64) float discarded[kMaxPoolRow];
  if (x_at_max == nullptr) x_at_max = discarded;
  if (kernels.pool_vector == 0) {
    for (int k = 0; k < outputs; ++k) {
      const float x[4] = {r0[2 * k], r0[2 * k + 1], r1[2 * k], r1[2 * k + 1]};
      const WindowMax max =
          FirstMax(x[0] * scale + shift, x[1] * scale + shift, x[2] * scale + shift, x[3] * scale + shift);
      out[k] = max.value;
      x_at_max[k] = x[max.code];
      if (indices != nullptr) indices->Put(max.code);
    }
    return;
  }
  uint32_t codes[kMaxPoolRow / 16];
  kernels.affine_max_pool_2x2(r0, r1, scale, shift, outputs, out, x_at_max, codes);
  if (indices != nullptr) PutCodes(codes, outputs, indices);
}

void MaxPool2x2RowBackward(const KernelTable& kernels, PackedBits::Reader* indices, const float* g, int outputs,
                           float* r0, float* r1) {
  assert(outputs <= kMaxPoolRow);
  if (kernels.pool_vector == 0) {
    for (int k = 0; k < outputs; ++k) {
      const int code = static_cast<int>(indices->Next());
      r0[2 * k] = code == 0 ? g[k] : 0.0f;
      r0[2 * k + 1] = code == 1 ? g[k] : 0.0f;
      r1[2 * k] = code == 2 ? g[k] : 0.0f;
      r1[2 * k + 1] = code == 3 ? g[k] : 0.0f;
    }
    return;
  }
  uint32_t codes[kMaxPoolRow / 16];
  for (int o = 0; o < outputs; o += 16) codes[o / 16] = static_cast<uint32_t>(indices->NextMany(std::min(16, outputs - o)));
  kernels.max_pool_2x2_backward(codes, g, outputs, r0, r1);
}

}  // namespace nanotune::nn
