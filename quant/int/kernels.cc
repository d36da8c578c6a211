#include "quant/int/kernels.h"

#include <algorithm>
#include <cassert>
#include <cstring>

#include "core/util/cpu_isa.h"
#include "core/util/mix64.h"
#include "quant/int/fixed_point.h"
#include "quant/int/internal/kernels_isa.h"
#include "quant/int/internal/kernels_loops.h"

namespace nanotune::quant {

namespace {

Isa Level() {
  static const Isa level = ActiveIsa();
  return level;
}

}  // namespace

void Im2Col(const Stage& s, const uint8_t* x, uint8_t* col) {
  switch (Level()) {
    case Isa::kAvx512: return Im2ColAvx512(s, x, col);
    case Isa::kAvx2: return Im2ColAvx2(s, x, col);
    case Isa::kPortable: return Im2ColLoops(s, x, col);
  }
}

void Im2ColPortable(const Stage& s, const uint8_t* x, uint8_t* col) { Im2ColLoops(s, x, col); }

int64_t VnniScratchBytes(const Stage& s) {
  // The baseline loops need the im2col (taps x pixels); the AVX-512 kernels their packed
  // copies and tables besides.
  if (Level() == Isa::kAvx512) return VnniScratchBytesAvx512(s);
  return int64_t{s.taps()} * s.out_pixels();
}

void ForwardAccumulate(const Stage& s, const uint8_t* x, uint8_t* col, int32_t* acc) {
  switch (Level()) {
    case Isa::kAvx512:
      return s.kind == StageKind::kConv ? ForwardAccumulateVnni(s, x, col, acc) : ForwardAccumulateAvx512(s, x, col, acc);
    case Isa::kAvx2: return ForwardAccumulateAvx2(s, x, col, acc);
    case Isa::kPortable: return ForwardAccumulateLoops(s, x, col, acc);
  }
}

void ForwardAccumulatePortable(const Stage& s, const uint8_t* x, uint8_t* col, int32_t* acc) {
  ForwardAccumulateLoops(s, x, col, acc);
}

int64_t Requantize(const Stage& s, int c, int32_t acc, int in_exp) {
  const int64_t product = int64_t{acc} * s.multiplier[c];
  const int64_t at_offset = RoundShift<int64_t>(product, s.offset_exp - (in_exp - s.scale_shift));
  return RoundShift<int64_t>(at_offset + s.offset[c], s.out_exp - s.offset_exp);
}

void RequantizeConv(const Stage& s, const int32_t* acc, int in_exp, uint8_t* y, uint8_t* relu_pass) {
  switch (Level()) {
    case Isa::kAvx512: return RequantizeConvAvx512(s, acc, in_exp, y, relu_pass);
    case Isa::kAvx2: return RequantizeConvAvx2(s, acc, in_exp, y, relu_pass);
    case Isa::kPortable: return RequantizeConvLoops(s, acc, in_exp, y, relu_pass);
  }
}

void RequantizeConvPortable(const Stage& s, const int32_t* acc, int in_exp, uint8_t* y, uint8_t* relu_pass) {
  RequantizeConvLoops(s, acc, in_exp, y, relu_pass);
}

void ForwardConv(const Stage& s, const uint8_t* x, int in_exp, uint8_t* col, int32_t* acc, uint8_t* y,
                 uint8_t* relu_pass) {
  if (Level() == Isa::kAvx512) return ForwardConvVnni(s, x, in_exp, col, y, relu_pass);
  ForwardAccumulate(s, x, col, acc);
  RequantizeConv(s, acc, in_exp, y, relu_pass);
}

void RequantizeLinear(const Stage& s, const int32_t* acc, int in_exp, int32_t* y) {
  for (int c = 0; c < s.out_c; ++c) {
    y[c] = static_cast<int32_t>(Saturate<int64_t>(Requantize(s, c, acc[c], in_exp), INT32_MIN, INT32_MAX));
  }
}

int64_t InputGradientScratch(const Stage& s, int count) {
  // The loops need a row of count * out_pixels; the AVX-512 kernels their planes.
  if (Level() == Isa::kAvx512) return InputGradientScratchAvx512(s, count);
  return int64_t{count} * s.out_pixels();
}

void InputGradientGroup(const Stage& s, const int16_t* d, int count, int32_t* dcol, int64_t* dx, const uint8_t* mask,
                        uint64_t* masked_max) {
  switch (Level()) {
    case Isa::kAvx512: return InputGradientGroupAvx512(s, d, count, dcol, dx, mask, masked_max);
    case Isa::kAvx2: return InputGradientGroupAvx2(s, d, count, dcol, dx, mask, masked_max);
    case Isa::kPortable: return InputGradientGroupPortable(s, d, count, dcol, dx, mask, masked_max);
  }
}

void InputGradientGroupPortable(const Stage& s, const int16_t* d, int count, int32_t* dcol, int64_t* dx,
                                const uint8_t* mask, uint64_t* masked_max) {
  InputGradientGroupLoops(s, d, count, dcol, dx);
  if (masked_max != nullptr) *masked_max = MaskedMaxAbsLoops(dx, mask, count * s.in_count());
}

void AccumulateWeightGradientRows(const int16_t* d, const uint8_t* col, int out_c, int taps, int64_t length,
                                  int64_t* g) {
  switch (Level()) {
    case Isa::kAvx512: return WeightGradientRowsAvx512(d, col, out_c, taps, length, g);
    case Isa::kAvx2: return WeightGradientRowsAvx2(d, col, out_c, taps, length, g);
    case Isa::kPortable: return WeightGradientRowsLoops(d, col, out_c, taps, length, g);
  }
}

void AccumulateWeightGradientRowsPortable(const int16_t* d, const uint8_t* col, int out_c, int taps, int64_t length,
                                          int64_t* g) {
  WeightGradientRowsLoops(d, col, out_c, taps, length, g);
}

void MaxPoolForward(const Stage& s, const uint8_t* x, uint8_t* y, uint8_t* argmax) {
  switch (Level()) {
    case Isa::kAvx512: return MaxPoolForwardAvx512(s, x, y, argmax);
    case Isa::kAvx2: return MaxPoolForwardAvx2(s, x, y, argmax);
    case Isa::kPortable: return MaxPoolForwardLoops(s, x, y, argmax);
  }
}

void MaxPoolForwardPortable(const Stage& s, const uint8_t* x, uint8_t* y, uint8_t* argmax) {
  MaxPoolForwardLoops(s, x, y, argmax);
}

bool PoolTilesItsInput(const Stage& s) {
  return s.stride == s.kernel && s.in_h == s.out_h * s.kernel && s.in_w == s.out_w * s.kernel;
}

void MaxPoolUnpool(const Stage& s, const int16_t* dy, const uint8_t* argmax, int16_t* dx) {
  assert(PoolTilesItsInput(s));
  switch (Level()) {
    case Isa::kAvx512: return MaxPoolUnpoolAvx512(s, dy, argmax, dx);
    case Isa::kAvx2: return MaxPoolUnpoolAvx2(s, dy, argmax, dx);
    case Isa::kPortable: return MaxPoolUnpoolLoops(s, dy, argmax, dx);
  }
}

void MaxPoolUnpoolPortable(const Stage& s, const int16_t* dy, const uint8_t* argmax, int16_t* dx) {
  MaxPoolUnpoolLoops(s, dy, argmax, dx);
}

void MaxPoolBackward(const Stage& s, const int64_t* dy, const uint8_t* argmax, int64_t* dx) {
  const int k = s.kernel;
  if (PoolTilesItsInput(s)) return SpreadToArgmaxLoops(s, dy, argmax, dx);  // Frontnet's 2x2 pool
  std::fill(dx, dx + s.in_count(), 0);
  for (int c = 0; c < s.out_c; ++c) {
    for (int oy = 0; oy < s.out_h; ++oy) {
      for (int ox = 0; ox < s.out_w; ++ox) {
        const int64_t o = (int64_t{c} * s.out_h + oy) * s.out_w + ox;
        const int ky = argmax[o] / k, kx = argmax[o] % k;
        dx[(int64_t{c} * s.in_h + oy * s.stride + ky) * s.in_w + ox * s.stride + kx] += dy[o];
      }
    }
  }
}

uint64_t MaskedMaxAbs(const int64_t* error, const uint8_t* y, int64_t length) {
  switch (Level()) {
    case Isa::kAvx512: return MaskedMaxAbsAvx512(error, y, length);
    case Isa::kAvx2: return MaskedMaxAbsAvx2(error, y, length);
    case Isa::kPortable: return MaskedMaxAbsLoops(error, y, length);
  }
  return 0;
}

uint64_t MaskedMaxAbsPortable(const int64_t* error, const uint8_t* y, int64_t length) {
  return MaskedMaxAbsLoops(error, y, length);
}

ErrorRowSums RoundErrorRow(const int64_t* error, const uint8_t* y, int64_t length, int shift, int16_t* e16) {
  switch (Level()) {
    case Isa::kAvx512: return RoundErrorRowAvx512(error, y, length, shift, e16);
    case Isa::kAvx2: return RoundErrorRowAvx2(error, y, length, shift, e16);
    case Isa::kPortable: return RoundErrorRowLoops(error, y, length, shift, e16);
  }
  return {};
}

ErrorRowSums RoundErrorRowPortable(const int64_t* error, const uint8_t* y, int64_t length, int shift, int16_t* e16) {
  return RoundErrorRowLoops(error, y, length, shift, e16);
}

void ScaleErrorRow(const int16_t* e16, int64_t m, int shift, int64_t length, int16_t* d16) {
  switch (Level()) {
    case Isa::kAvx512: return ScaleErrorRowAvx512(e16, m, shift, length, d16);
    case Isa::kAvx2: return ScaleErrorRowAvx2(e16, m, shift, length, d16);
    case Isa::kPortable: return ScaleErrorRowLoops(e16, m, shift, length, d16);
  }
}

void ScaleErrorRowPortable(const int16_t* e16, int64_t m, int shift, int64_t length, int16_t* d16) {
  ScaleErrorRowLoops(e16, m, shift, length, d16);
}

void SquareRoots(const uint64_t* v, int64_t n, uint64_t* root) {
  switch (Level()) {
    case Isa::kAvx512: return SquareRootsAvx512(v, n, root);
    case Isa::kAvx2: return SquareRootsAvx2(v, n, root);
    case Isa::kPortable: return SquareRootsLoops(v, n, root);
  }
}

void SquareRootsPortable(const uint64_t* v, int64_t n, uint64_t* root) { SquareRootsLoops(v, n, root); }

void AdamMoments(const int64_t* g, int64_t n, int g_shift, int64_t c1, int64_t c2, int root_shift, int64_t* m,
                 int64_t* v, uint64_t* root_input) {
  switch (Level()) {
    case Isa::kAvx512: return AdamMomentsAvx512(g, n, g_shift, c1, c2, root_shift, m, v, root_input);
    case Isa::kAvx2: return AdamMomentsAvx2(g, n, g_shift, c1, c2, root_shift, m, v, root_input);
    case Isa::kPortable: return AdamMomentsLoops(g, n, g_shift, c1, c2, root_shift, m, v, root_input);
  }
}

void AdamMomentsPortable(const int64_t* g, int64_t n, int g_shift, int64_t c1, int64_t c2, int root_shift, int64_t* m,
                         int64_t* v, uint64_t* root_input) {
  AdamMomentsLoops(g, n, g_shift, c1, c2, root_shift, m, v, root_input);
}

bool DropoutKeeps(int32_t drop_q31, uint64_t seed, uint64_t step, int64_t n, int64_t f, int64_t features) {
  uint8_t keep = 0;
  DropoutKeepMask(drop_q31, seed, step, n * features + f, 1, &keep);  // the same hash input
  return keep != 0;
}

void DropoutKeepMask(int32_t drop_q31, uint64_t seed, uint64_t step, int64_t n, int64_t features, uint8_t* keep) {
  assert(drop_q31 >= 0);
  if (drop_q31 == 0) {  // (1 - 0) 2^64 does not fit the threshold's 64 bits
    std::fill_n(keep, features, uint8_t{1});
    return;
  }
  const uint64_t keep_below = (uint64_t{1u << 31} - static_cast<uint64_t>(drop_q31)) << 33;
  const uint64_t first = MixSeed(seed, step) + static_cast<uint64_t>(n * features);
  for (int64_t f = 0; f < features; ++f) keep[f] = Mix64(first + static_cast<uint64_t>(f)) < keep_below;
}

DropoutScale DropoutScaleOf(int32_t drop_q31) {
  assert(drop_q31 >= 0);
  const uint64_t keep = uint64_t{1u << 31} - static_cast<uint64_t>(drop_q31);  // (1 - p) 2^31, 1..2^31
  DropoutScale scale;
  while ((keep << scale.exp_gain) < (uint64_t{1} << 31)) ++scale.exp_gain;  // 2^k (1 - p) in [1, 2)
  // 2^15 / (2^k (1 - p)) rounded to nearest: in [2^14, 2^15].
  const int fraction_bits = 15;
  uint64_t m = ((uint64_t{1} << (31 + fraction_bits - scale.exp_gain)) + keep / 2) / keep;
  int shift = fraction_bits;
  while (shift > 0 && m % 2 == 0) {  // p = 1/2, 3/4, ...: the exact power of two
    m /= 2;
    --shift;
  }
  scale.multiplier = static_cast<int32_t>(m);
  scale.shift = shift;
  return scale;
}

}  // namespace nanotune::quant
