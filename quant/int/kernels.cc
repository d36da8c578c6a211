#include "quant/int/kernels.h"

#include <algorithm>
#include <cstring>

#include "core/util/mix64.h"
#include "quant/int/fixed_point.h"

namespace nanotune::quant {

void Im2Col(const Stage& s, const uint8_t* x, uint8_t* col) {
  const int k = s.kernel, pixels = s.out_pixels();
  for (int ic = 0; ic < s.in_c; ++ic) {
    for (int ky = 0; ky < k; ++ky) {
      for (int kx = 0; kx < k; ++kx) {
        uint8_t* row = col + (int64_t{ic} * k * k + ky * k + kx) * pixels;
        for (int oy = 0; oy < s.out_h; ++oy) {
          const int iy = oy * s.stride - s.padding + ky;
          for (int ox = 0; ox < s.out_w; ++ox) {
            const int ix = ox * s.stride - s.padding + kx;
            const bool inside = iy >= 0 && iy < s.in_h && ix >= 0 && ix < s.in_w;
            row[oy * s.out_w + ox] = inside ? x[(int64_t{ic} * s.in_h + iy) * s.in_w + ix] : 0;
          }
        }
      }
    }
  }
}

void ForwardAccumulate(const Stage& s, const uint8_t* x, uint8_t* col, int32_t* acc) {
  const int taps = s.taps(), pixels = s.out_pixels();
  if (s.kind == StageKind::kLinear) {
    for (int oc = 0; oc < s.out_c; ++oc) {
      const int8_t* w = s.weight.data() + int64_t{oc} * taps;
      int32_t sum = 0;
      for (int k = 0; k < taps; ++k) sum += int32_t{w[k]} * int32_t{x[k]};
      acc[oc] = sum;
    }
    return;
  }
  Im2Col(s, x, col);
  for (int oc = 0; oc < s.out_c; ++oc) {
    int32_t* out = acc + int64_t{oc} * pixels;
    std::fill(out, out + pixels, 0);
    const int8_t* w = s.weight.data() + int64_t{oc} * taps;
    for (int k = 0; k < taps; ++k) {
      const int32_t wk = w[k];
      const uint8_t* row = col + int64_t{k} * pixels;
      for (int p = 0; p < pixels; ++p) out[p] += wk * int32_t{row[p]};
    }
  }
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

void InputGradient(const Stage& s, const int16_t* d, int64_t* dx) {
  const int taps = s.taps(), pixels = s.out_pixels(), k = s.kernel;
  std::fill(dx, dx + s.in_count(), 0);
  if (s.kind == StageKind::kLinear) {
    for (int oc = 0; oc < s.out_c; ++oc) {
      const int8_t* w = s.weight.data() + int64_t{oc} * taps;
      for (int t = 0; t < taps; ++t) dx[t] += int64_t{w[t]} * d[oc];
    }
    return;
  }
  // dcol[t][p] = sum_oc w[oc][t] d[oc][p], scattered back (col2im) as it is formed.
  // |w d| <= 127 * 32767 < 2^22, so int32 holds the sum of up to 512 channels exactly.
  std::vector<int32_t> dcol(pixels);
  for (int t = 0; t < taps; ++t) {
    std::fill(dcol.begin(), dcol.end(), 0);
    for (int oc = 0; oc < s.out_c; ++oc) {
      const int32_t w = s.weight[int64_t{oc} * taps + t];
      if (w == 0) continue;
      const int16_t* drow = d + int64_t{oc} * pixels;
      for (int p = 0; p < pixels; ++p) dcol[p] += w * drow[p];
    }
    const int ic = t / (k * k), ky = (t / k) % k, kx = t % k;
    for (int oy = 0; oy < s.out_h; ++oy) {
      const int iy = oy * s.stride - s.padding + ky;
      if (iy < 0 || iy >= s.in_h) continue;
      for (int ox = 0; ox < s.out_w; ++ox) {
        const int ix = ox * s.stride - s.padding + kx;
        if (ix < 0 || ix >= s.in_w) continue;
        dx[(int64_t{ic} * s.in_h + iy) * s.in_w + ix] += dcol[oy * s.out_w + ox];
      }
    }
  }
}

void AccumulateWeightGradient(const Stage& s, const int16_t* d, const uint8_t* col, int64_t* g) {
  const int taps = s.taps(), pixels = s.out_pixels();
  // Partial sums of 128 products (|d x| < 2^23) cannot overflow int32: exact.
  constexpr int kChunk = 128;
  for (int oc = 0; oc < s.out_c; ++oc) {
    const int16_t* drow = d + int64_t{oc} * pixels;
    int64_t* grow = g + int64_t{oc} * taps;
    for (int t = 0; t < taps; ++t) {
      const uint8_t* crow = col + int64_t{t} * pixels;
      int64_t total = 0;
      for (int begin = 0; begin < pixels; begin += kChunk) {
        const int end = std::min(pixels, begin + kChunk);
        int32_t partial = 0;
        for (int p = begin; p < end; ++p) partial += int32_t{drow[p]} * int32_t{crow[p]};
        total += partial;
      }
      grow[t] += total;
    }
  }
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
