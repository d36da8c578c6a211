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

uint64_t LowCodes(uint32_t codes, int count) { return codes & ((uint64_t{1} << (2 * count)) - 1); }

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
  const int vector_outputs = outputs / 16 * 16;
  kernels.max_pool_2x2(r0, r1, vector_outputs, out, codes);
  if (indices != nullptr) {
    for (int q = 0; q < vector_outputs / 16; ++q) indices->PutMany(codes[q], 16);
  }
  const int tail = outputs - vector_outputs;
  if (tail == 0) return;
  // The last outputs on 16-output rows padded with windows whose results are dropped.
  alignas(64) float t0[32] = {}, t1[32] = {}, t_out[16];
  std::copy(r0 + 2 * vector_outputs, r0 + 2 * outputs, t0);
  std::copy(r1 + 2 * vector_outputs, r1 + 2 * outputs, t1);
  uint32_t tail_codes;
  kernels.max_pool_2x2(t0, t1, 16, t_out, &tail_codes);
  std::copy(t_out, t_out + tail, out + vector_outputs);
  if (indices != nullptr) indices->PutMany(LowCodes(tail_codes, tail), tail);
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
  const int vector_outputs = outputs / 16 * 16;
  kernels.affine_max_pool_2x2(r0, r1, scale, shift, vector_outputs, out, x_at_max, codes);
  if (indices != nullptr) {
    for (int q = 0; q < vector_outputs / 16; ++q) indices->PutMany(codes[q], 16);
  }
  const int tail = outputs - vector_outputs;
  if (tail == 0) return;
  // The last outputs on 16-output rows padded with windows whose results are dropped.
  alignas(64) float t0[32] = {}, t1[32] = {}, t_out[16], t_x[16];
  std::copy(r0 + 2 * vector_outputs, r0 + 2 * outputs, t0);
  std::copy(r1 + 2 * vector_outputs, r1 + 2 * outputs, t1);
  uint32_t tail_codes;
  kernels.affine_max_pool_2x2(t0, t1, scale, shift, 16, t_out, t_x, &tail_codes);
  std::copy(t_out, t_out + tail, out + vector_outputs);
  std::copy(t_x, t_x + tail, x_at_max + vector_outputs);
  if (indices != nullptr) indices->PutMany(LowCodes(tail_codes, tail), tail);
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
  const int vector_outputs = outputs / 16 * 16;
  for (int q = 0; q < vector_outputs / 16; ++q) codes[q] = static_cast<uint32_t>(indices->NextMany(16));
  kernels.max_pool_2x2_backward(codes, g, vector_outputs, r0, r1);
  const int tail = outputs - vector_outputs;
  if (tail == 0) return;
  alignas(64) float t0[32], t1[32], t_g[16] = {};
  std::copy(g + vector_outputs, g + outputs, t_g);
  const uint32_t tail_codes = static_cast<uint32_t>(indices->NextMany(tail));
  kernels.max_pool_2x2_backward(&tail_codes, t_g, 16, t0, t1);
  std::copy(t0, t0 + 2 * tail, r0 + 2 * vector_outputs);
  std::copy(t1, t1 + 2 * tail, r1 + 2 * vector_outputs);
}

}  // namespace nanotune::nn
