#include "quant/int/kernels.h"

#include <algorithm>
#include <cstring>

#include "core/util/cpu_isa.h"
#include "core/util/mix64.h"
#include "quant/int/fixed_point.h"
#include "quant/int/kernels_isa.h"
#include "quant/int/kernels_loops.h"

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
  // The plain im2col (taps x pixels) followed by the packed copy: [tap group of 4]
  // [pixel, padded to 16][4 taps].
  const int64_t groups = (s.taps() + 3) / 4, padded = (int64_t{s.out_pixels()} + 15) / 16 * 16;
  return int64_t{s.taps()} * s.out_pixels() + groups * padded * 4;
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

void RequantizeConv(const Stage& s, const int32_t* acc, int in_exp, uint8_t* y) {
  const int pixels = s.out_pixels();
  for (int c = 0; c < s.out_c; ++c) {
    for (int p = 0; p < pixels; ++p) {
      const int64_t i = int64_t{c} * pixels + p;
      y[i] = static_cast<uint8_t>(Saturate<int64_t>(Requantize(s, c, acc[i], in_exp), 0, 255));
    }
  }
}

void RequantizeLinear(const Stage& s, const int32_t* acc, int in_exp, int32_t* y) {
  for (int c = 0; c < s.out_c; ++c) {
    y[c] = static_cast<int32_t>(Saturate<int64_t>(Requantize(s, c, acc[c], in_exp), INT32_MIN, INT32_MAX));
  }
}

void InputGradientGroup(const Stage& s, const int16_t* d, int count, int32_t* dcol, int64_t* dx) {
  switch (Level()) {
    case Isa::kAvx512: return InputGradientGroupAvx512(s, d, count, dcol, dx);
    case Isa::kAvx2: return InputGradientGroupAvx2(s, d, count, dcol, dx);
    case Isa::kPortable: return InputGradientGroupLoops(s, d, count, dcol, dx);
  }
}

void InputGradientGroupPortable(const Stage& s, const int16_t* d, int count, int32_t* dcol, int64_t* dx) {
  InputGradientGroupLoops(s, d, count, dcol, dx);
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
  const int k = s.kernel;
  for (int c = 0; c < s.out_c; ++c) {
    for (int oy = 0; oy < s.out_h; ++oy) {
      for (int ox = 0; ox < s.out_w; ++ox) {
        int best = -1, best_index = 0;
        for (int ky = 0; ky < k; ++ky) {
          for (int kx = 0; kx < k; ++kx) {
            const int v = x[(int64_t{c} * s.in_h + oy * s.stride + ky) * s.in_w + ox * s.stride + kx];
            if (v > best) {
              best = v;
              best_index = ky * k + kx;
            }
          }
        }
        const int64_t o = (int64_t{c} * s.out_h + oy) * s.out_w + ox;
        y[o] = static_cast<uint8_t>(best);
        if (argmax != nullptr) argmax[o] = static_cast<uint8_t>(best_index);
      }
    }
  }
}

void MaxPoolBackward(const Stage& s, const int64_t* dy, const uint8_t* argmax, int64_t* dx) {
  const int k = s.kernel;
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

bool DropoutKeeps(uint64_t seed, uint64_t step, int64_t n, int64_t f, int64_t features) {
  return (Mix64(MixSeed(seed, step) + static_cast<uint64_t>(n * features + f)) & 1u) != 0;
}

}  // namespace nanotune::quant
