#pragma once
// The loops of every integer kernel (kernels.h), included by the baseline
// (kernels.cc) and by each level's unit (kernels_avx2.cc, kernels_avx512.cc), which
// compile them with their own target flags: the compiler vectorises the same source for
// each level, and since every sum is exact, each level gives the same bits.
//
// Internal linkage only (an unnamed namespace, plain loops, no library templates): a
// level's unit must not emit a symbol that the linker could also hand to baseline code
// (test/quant/no_float_test.cc checks the units' symbols). Include nowhere else.

#include <cstdint>

#include "quant/int/int_model.h"

namespace nanotune::quant {
namespace {

// The output columns of a row whose tap at kernel column kx reads inside the input:
// ox in [first, end) has input column ix = ox * stride + shift within [0, in_w).
struct InsideColumns {
  int shift = 0, first = 0, end = 0;
};

inline InsideColumns InsideColumnsOf(const Stage& s, int kx) {
  InsideColumns c;
  c.shift = kx - s.padding;
  while (c.first < s.out_w && c.first * s.stride + c.shift < 0) ++c.first;
  c.end = s.out_w;
  while (c.end > c.first && (c.end - 1) * s.stride + c.shift >= s.in_w) --c.end;
  return c;
}

// col [taps][out_pixels] of one sample's input x [in_c][in_h][in_w] (zero padding).
// Each output row is split into the columns left of the input, inside it and right of
// it, so the inner loop has no test. `copy(in, out, n)` does out[i] = in[i] and
// `copy_even(in, out, n)` out[i] = in[2 i] for i < n: a level may give vector versions
// (the compiler leaves the strided loop scalar, and the plain one on Frontnet's rows of
// 5 to 20 bytes).
template <typename Copy, typename CopyEven>
inline void Im2ColRows(const Stage& s, const uint8_t* x, uint8_t* col, Copy&& copy, CopyEven&& copy_even) {
  const int k = s.kernel, stride = s.stride, out_w = s.out_w, pixels = s.out_pixels();
  for (int ic = 0; ic < s.in_c; ++ic) {
    const uint8_t* plane = x + int64_t{ic} * s.in_h * s.in_w;
    for (int ky = 0; ky < k; ++ky) {
      for (int kx = 0; kx < k; ++kx) {
        uint8_t* row = col + (int64_t{ic} * k * k + ky * k + kx) * pixels;
        const auto [shift, first, end] = InsideColumnsOf(s, kx);
        for (int oy = 0; oy < s.out_h; ++oy) {
          // Bytes may alias anything: without __restrict the copies stay scalar.
          uint8_t* __restrict out = row + oy * out_w;
          const int iy = oy * stride - s.padding + ky;
          if (iy < 0 || iy >= s.in_h) {
            for (int ox = 0; ox < out_w; ++ox) out[ox] = 0;
            continue;
          }
          const uint8_t* __restrict in = plane + int64_t{iy} * s.in_w + shift;
          for (int ox = 0; ox < first; ++ox) out[ox] = 0;
          if (stride == 1) {
            copy(in + first, out + first, end - first);
          } else if (stride == 2) {
            copy_even(in + 2 * first, out + first, end - first);
          } else {
            for (int ox = first; ox < end; ++ox) out[ox] = in[ox * stride];
          }
          for (int ox = end; ox < out_w; ++ox) out[ox] = 0;
        }
      }
    }
  }
}

inline void Im2ColLoops(const Stage& s, const uint8_t* x, uint8_t* col) {
  Im2ColRows(
      s, x, col,
      [](const uint8_t* __restrict in, uint8_t* __restrict out, int n) {
        for (int i = 0; i < n; ++i) out[i] = in[i];
      },
      [](const uint8_t* __restrict in, uint8_t* __restrict out, int n) {
        for (int i = 0; i < n; ++i) out[i] = in[2 * i];
      });
}

// acc [out_c][out_pixels] = W col for a conv stage (col from Im2ColLoops), or W x for
// a linear one. Four taps a pass over the output row: a quarter of its
// read-modify-writes. Exact: CheckIntModel bounds taps to 65536, and 65536 x 127 x 255
// < 2^31.
inline void ForwardAccumulateLoops(const Stage& s, const uint8_t* x, uint8_t* col, int32_t* acc) {
  const int taps = s.taps(), pixels = s.out_pixels();
  const int8_t* weight = s.weight.data();
  if (s.kind == StageKind::kLinear) {
    for (int oc = 0; oc < s.out_c; ++oc) {
      const int8_t* w = weight + int64_t{oc} * taps;
      int32_t sum = 0;
      for (int t = 0; t < taps; ++t) sum += int32_t{w[t]} * int32_t{x[t]};
      acc[oc] = sum;
    }
    return;
  }
  Im2ColLoops(s, x, col);
  for (int oc = 0; oc < s.out_c; ++oc) {
    int32_t* out = acc + int64_t{oc} * pixels;
    for (int p = 0; p < pixels; ++p) out[p] = 0;
    const int8_t* w = weight + int64_t{oc} * taps;
    int t = 0;
    for (; t + 4 <= taps; t += 4) {
      const int32_t w0 = w[t], w1 = w[t + 1], w2 = w[t + 2], w3 = w[t + 3];
      const uint8_t* r0 = col + int64_t{t} * pixels;
      const uint8_t* r1 = r0 + pixels;
      const uint8_t* r2 = r1 + pixels;
      const uint8_t* r3 = r2 + pixels;
      for (int p = 0; p < pixels; ++p) {
        out[p] += w0 * int32_t{r0[p]} + w1 * int32_t{r1[p]} + w2 * int32_t{r2[p]} + w3 * int32_t{r3[p]};
      }
    }
    for (; t < taps; ++t) {
      const int32_t wt = w[t];
      const uint8_t* row = col + int64_t{t} * pixels;
      for (int p = 0; p < pixels; ++p) out[p] += wt * int32_t{row[p]};
    }
  }
}

// dx += tap t's share of the input gradient: dcol [count x out_pixels] (tap t's row
// of W^T d for each sample) added where tap t reads its input (col2im); a linear
// stage's tap t is input t. Each output row is split as in im2col (InsideColumns), so
// the inner loop has no test.
inline void ScatterTapRow(const Stage& s, int t, const int32_t* dcol, int count, int64_t* dx) {
  const int64_t in_count = s.in_count(), pixels = s.out_pixels();
  if (s.kind == StageKind::kLinear) {  // one "pixel" per sample
    for (int j = 0; j < count; ++j) dx[j * in_count + t] += dcol[j];
    return;
  }
  const int k = s.kernel, stride = s.stride, out_w = s.out_w;
  const int ic = t / (k * k), ky = (t / k) % k, kx = t % k;
  const auto [shift, first, end] = InsideColumnsOf(s, kx);
  for (int j = 0; j < count; ++j) {
    for (int oy = 0; oy < s.out_h; ++oy) {
      const int iy = oy * stride - s.padding + ky;
      if (iy < 0 || iy >= s.in_h) continue;
      int64_t* dx_row = dx + j * in_count + (int64_t{ic} * s.in_h + iy) * s.in_w + shift;
      const int32_t* dcol_row = dcol + j * pixels + oy * out_w;
      if (stride == 1) {
        for (int ox = first; ox < end; ++ox) dx_row[ox] += dcol_row[ox];
      } else {
        for (int ox = first; ox < end; ++ox) dx_row[ox * stride] += dcol_row[ox];
      }
    }
  }
}

// The input gradient of `count` samples of a conv or linear stage at once: d holds
// their dL/dacc side by side per channel, [out_c][count * out_pixels], so that a
// stage with small outputs still has rows long enough to vectorise; dx [count]
// [in_c][in_h][in_w] (zeroed here) = W^T d, scattered back (col2im) one tap at a time.
// `dcol` is scratch of count * out_pixels int32. Exact: |w d| <= 127 * 32767 < 2^22,
// so int32 holds the sum over up to 512 channels (CheckIntModel bounds out_c), and dx
// is int64.
inline void InputGradientGroupLoops(const Stage& s, const int16_t* d, int count, int32_t* dcol, int64_t* dx) {
  const int taps = s.taps(), pixels = s.out_pixels();
  const int8_t* weight = s.weight.data();
  const int64_t in_count = s.in_count(), length = int64_t{count} * pixels;
  for (int64_t i = 0; i < count * in_count; ++i) dx[i] = 0;
  for (int t = 0; t < taps; ++t) {
    // dcol[j] = sum_oc w[oc][t] d[oc][j], four channels a pass (a quarter of the
    // read-modify-writes of dcol).
    for (int64_t j = 0; j < length; ++j) dcol[j] = 0;
    int oc = 0;
    for (; oc + 4 <= s.out_c; oc += 4) {
      const int32_t w0 = weight[int64_t{oc} * taps + t], w1 = weight[int64_t{oc + 1} * taps + t],
                    w2 = weight[int64_t{oc + 2} * taps + t], w3 = weight[int64_t{oc + 3} * taps + t];
      const int16_t* d0 = d + oc * length;
      const int16_t* d1 = d0 + length;
      const int16_t* d2 = d1 + length;
      const int16_t* d3 = d2 + length;
      for (int64_t j = 0; j < length; ++j) dcol[j] += w0 * d0[j] + w1 * d1[j] + w2 * d2[j] + w3 * d3[j];
    }
    for (; oc < s.out_c; ++oc) {
      const int32_t w = weight[int64_t{oc} * taps + t];
      const int16_t* drow = d + oc * length;
      for (int64_t j = 0; j < length; ++j) dcol[j] += w * drow[j];
    }
    ScatterTapRow(s, t, dcol, count, dx);
  }
}

// g [out_c][taps] += sum_j d[oc][j] col[t][j] over rows of `length`: the weight
// gradient of one sample (length = out_pixels, col from im2col) or of several side by
// side. Exact: partial sums of 128 products (|d x| < 2^23) cannot overflow int32.
inline void WeightGradientRowsLoops(const int16_t* d, const uint8_t* col, int out_c, int taps, int64_t length,
                                    int64_t* g) {
  constexpr int64_t kChunk = 128;
  int oc = 0;
  // Four channels a pass over a tap's row: each col byte is loaded once for four sums.
  for (; oc + 4 <= out_c; oc += 4) {
    const int16_t* d0 = d + oc * length;
    const int16_t* d1 = d0 + length;
    const int16_t* d2 = d1 + length;
    const int16_t* d3 = d2 + length;
    int64_t* g0 = g + int64_t{oc} * taps;
    for (int t = 0; t < taps; ++t) {
      const uint8_t* crow = col + t * length;
      int64_t total0 = 0, total1 = 0, total2 = 0, total3 = 0;
      for (int64_t begin = 0; begin < length; begin += kChunk) {
        const int64_t end = length - begin < kChunk ? length : begin + kChunk;
        int32_t p0 = 0, p1 = 0, p2 = 0, p3 = 0;
        for (int64_t j = begin; j < end; ++j) {
          const int32_t c = crow[j];
          p0 += int32_t{d0[j]} * c;
          p1 += int32_t{d1[j]} * c;
          p2 += int32_t{d2[j]} * c;
          p3 += int32_t{d3[j]} * c;
        }
        total0 += p0;
        total1 += p1;
        total2 += p2;
        total3 += p3;
      }
      g0[t] += total0;
      g0[taps + t] += total1;
      g0[2 * int64_t{taps} + t] += total2;
      g0[3 * int64_t{taps} + t] += total3;
    }
  }
  for (; oc < out_c; ++oc) {
    const int16_t* drow = d + oc * length;
    int64_t* grow = g + int64_t{oc} * taps;
    for (int t = 0; t < taps; ++t) {
      const uint8_t* crow = col + t * length;
      int64_t total = 0;
      for (int64_t begin = 0; begin < length; begin += kChunk) {
        const int64_t end = length - begin < kChunk ? length : begin + kChunk;
        int32_t partial = 0;
        for (int64_t j = begin; j < end; ++j) partial += int32_t{drow[j]} * int32_t{crow[j]};
        total += partial;
      }
      grow[t] += total;
    }
  }
}

// RoundShift(v, shift) (fixed_point.h) as (v * scale + half) >> right for a shift
// fixed over a loop: the same value for either sign of the shift, in a form the
// compiler vectorises.
struct LoopShift {
  int64_t scale = 1, half = 0;
  int right = 0;
};

inline LoopShift MakeLoopShift(int shift) {
  LoopShift r;
  if (shift <= 0) {
    r.scale = int64_t{1} << -shift;
  } else {
    r.half = int64_t{1} << (shift - 1);
    r.right = shift;
  }
  return r;
}

// Requantize (kernels.cc) of every output of a conv stage, ReLU and saturation to
// uint8: y = clamp(RoundShift(RoundShift(acc m_c, s1) + b_c, s2), 0, 255); with
// relu_pass, also relu_pass = max(y, [RoundShift(acc m_c, s1) + b_c > 0]) (kernels.h).
inline void RequantizeConvLoops(const Stage& s, const int32_t* acc, int in_exp, uint8_t* y,
                                uint8_t* relu_pass = nullptr) {
  const LoopShift first = MakeLoopShift(s.offset_exp - (in_exp - s.scale_shift));
  const LoopShift second = MakeLoopShift(s.out_exp - s.offset_exp);
  const int pixels = s.out_pixels();
  for (int c = 0; c < s.out_c; ++c) {
    const int64_t m = s.multiplier[c], b = s.offset[c];
    const int32_t* in = acc + int64_t{c} * pixels;
    uint8_t* out = y + int64_t{c} * pixels;
    for (int p = 0; p < pixels; ++p) {
      const int64_t at_offset = (int64_t{in[p]} * m * first.scale + first.half) >> first.right;
      const int64_t v = ((at_offset + b) * second.scale + second.half) >> second.right;
      out[p] = static_cast<uint8_t>(v < 0 ? 0 : (v > 255 ? 255 : v));
    }
    if (relu_pass == nullptr) continue;
    uint8_t* pass = relu_pass + int64_t{c} * pixels;
    for (int p = 0; p < pixels; ++p) {
      const bool positive = ((int64_t{in[p]} * m * first.scale + first.half) >> first.right) + b > 0;
      pass[p] = out[p] > 0 ? out[p] : static_cast<uint8_t>(positive);
    }
  }
}

// Max pool (no padding): y = window maximum; with kArgmax, argmax = kh * kernel + kw of
// the first maximum in row-major window order (a later tap replaces it only if larger).
template <bool kArgmax>
inline void MaxPoolForwardRows(const Stage& s, const uint8_t* x, uint8_t* y, uint8_t* argmax) {
  const int k = s.kernel, stride = s.stride, out_w = s.out_w;
  for (int c = 0; c < s.out_c; ++c) {
    for (int oy = 0; oy < s.out_h; ++oy) {
      const uint8_t* window_row = x + (int64_t{c} * s.in_h + oy * stride) * s.in_w;
      const int64_t o = (int64_t{c} * s.out_h + oy) * out_w;
      uint8_t* best = y + o;
      uint8_t* index = kArgmax ? argmax + o : nullptr;
      for (int ox = 0; ox < out_w; ++ox) best[ox] = window_row[ox * stride];
      if (kArgmax) {
        for (int ox = 0; ox < out_w; ++ox) index[ox] = 0;
      }
      for (int ky = 0; ky < k; ++ky) {
        for (int kx = ky == 0 ? 1 : 0; kx < k; ++kx) {
          const uint8_t* in = window_row + int64_t{ky} * s.in_w + kx;
          const uint8_t tap = static_cast<uint8_t>(ky * k + kx);
          for (int ox = 0; ox < out_w; ++ox) {
            const uint8_t v = in[ox * stride];
            const bool larger = v > best[ox];
            best[ox] = larger ? v : best[ox];
            if (kArgmax) index[ox] = larger ? tap : index[ox];
          }
        }
      }
    }
  }
}

inline void MaxPoolForwardLoops(const Stage& s, const uint8_t* x, uint8_t* y, uint8_t* argmax) {
  if (argmax != nullptr) {
    MaxPoolForwardRows<true>(s, x, y, argmax);
  } else {
    MaxPoolForwardRows<false>(s, x, y, nullptr);
  }
}

// dx = each window's dy at its argmax, 0 elsewhere, for a max pool whose windows tile
// its input: each input is written once, so nothing needs clearing first. The int64
// error of MaxPoolBackward and the int16 D of MaxPoolUnpool.
template <typename T>
inline void SpreadToArgmaxLoops(const Stage& s, const T* dy, const uint8_t* argmax, T* dx) {
  const int k = s.kernel;
  for (int c = 0; c < s.out_c; ++c) {
    for (int oy = 0; oy < s.out_h; ++oy) {
      const int64_t o_row = (int64_t{c} * s.out_h + oy) * s.out_w;
      for (int ky = 0; ky < k; ++ky) {
        T* row = dx + (int64_t{c} * s.in_h + int64_t{oy} * k + ky) * s.in_w;
        for (int ox = 0; ox < s.out_w; ++ox) {
          const int64_t o = o_row + ox;
          for (int kx = 0; kx < k; ++kx) row[ox * k + kx] = argmax[o] == ky * k + kx ? dy[o] : T{0};
        }
      }
    }
  }
}

// Windows [0, n) of one output row of a 2x2 unpool: d and a are the row's D and
// argmax, top and bottom the two input rows its windows spread into. A window's two
// values in each row go as one little-endian 32-bit word (x86; top and bottom start at
// even offsets, which keeps the words aligned).
inline void UnpoolRow2x2Loops(const int16_t* d, const uint8_t* a, int16_t* top, int16_t* bottom, int n) {
  typedef uint32_t __attribute__((may_alias)) PairWord;
  PairWord* top_pairs = reinterpret_cast<PairWord*>(top);
  PairWord* bottom_pairs = reinterpret_cast<PairWord*>(bottom);
  for (int ox = 0; ox < n; ++ox) {
    const uint32_t v = static_cast<uint16_t>(d[ox]);
    const uint32_t where = a[ox];
    top_pairs[ox] = (where == 0 ? v : 0u) | (where == 1 ? v << 16 : 0u);
    bottom_pairs[ox] = (where == 2 ? v : 0u) | (where == 3 ? v << 16 : 0u);
  }
}

// SpreadToArgmaxLoops for int16 D (kernels.h, MaxPoolUnpool); 2x2 windows an output row
// at a time by `row(d, a, top, bottom, out_w)` (UnpoolRow2x2Loops' arguments): a level
// may give a vector version.
template <typename Row>
inline void MaxPoolUnpoolRows(const Stage& s, const int16_t* dy, const uint8_t* argmax, int16_t* dx, Row&& row) {
  if (s.kernel != 2) return SpreadToArgmaxLoops(s, dy, argmax, dx);
  const int out_w = s.out_w, in_w = s.in_w;
  for (int64_t r = 0; r < int64_t{s.out_c} * s.out_h; ++r) {  // channel-major output rows
    int16_t* top = dx + r * 2 * in_w;  // input rows 2 oy and 2 oy + 1 of the channel
    row(dy + r * out_w, argmax + r * out_w, top, top + in_w, out_w);
  }
}

inline void MaxPoolUnpoolLoops(const Stage& s, const int16_t* dy, const uint8_t* argmax, int16_t* dx) {
  MaxPoolUnpoolRows(s, dy, argmax, dx, UnpoolRow2x2Loops);
}

// RoundToInt16 (fixed_point.h) with a shift >= 0 fixed over a loop.
inline int16_t RoundToInt16Loop(int64_t v, const LoopShift& shift) {
  const int64_t r = (v + shift.half) >> shift.right;
  return static_cast<int16_t>(r < -32767 ? -32767 : (r > 32767 ? 32767 : r));
}

inline uint64_t AbsLoop(int64_t v) { return v < 0 ? uint64_t(0) - uint64_t(v) : uint64_t(v); }

inline uint64_t MaskedMaxAbsLoops(const int64_t* error, const uint8_t* y, int64_t length) {
  uint64_t best = 0;
  if (y == nullptr) {
    for (int64_t i = 0; i < length; ++i) {
      const uint64_t a = AbsLoop(error[i]);
      best = a > best ? a : best;
    }
    return best;
  }
  for (int64_t i = 0; i < length; ++i) {
    const uint64_t a = y[i] != 0 ? AbsLoop(error[i]) : 0;
    best = a > best ? a : best;
  }
  return best;
}

inline ErrorRowSums RoundErrorRowLoops(const int64_t* error, const uint8_t* y, int64_t length, int shift,
                                       int16_t* e16) {
  const LoopShift rounding = MakeLoopShift(shift);
  int64_t sum_e = 0, sum_ey = 0;
  int32_t largest = 0;
  if (y == nullptr) {
    for (int64_t i = 0; i < length; ++i) {
      const int16_t e = RoundToInt16Loop(error[i], rounding);
      e16[i] = e;
      sum_e += e;
      const int32_t a = e < 0 ? -int32_t{e} : int32_t{e};
      largest = a > largest ? a : largest;
    }
  } else {
    for (int64_t i = 0; i < length; ++i) {
      const int16_t e = y[i] != 0 ? RoundToInt16Loop(error[i], rounding) : int16_t{0};
      e16[i] = e;
      sum_e += e;
      sum_ey += int32_t{e} * int32_t{y[i]};
      const int32_t a = e < 0 ? -int32_t{e} : int32_t{e};
      largest = a > largest ? a : largest;
    }
  }
  ErrorRowSums sums;
  sums.e = sum_e;
  sums.ey = sum_ey;
  sums.max_abs = static_cast<uint64_t>(largest);
  return sums;
}

inline void ScaleErrorRowLoops(const int16_t* e16, int64_t m, int shift, int64_t length, int16_t* d16) {
  const LoopShift rounding = MakeLoopShift(shift);
  for (int64_t i = 0; i < length; ++i) d16[i] = RoundToInt16Loop(int64_t{e16[i]} * m, rounding);
}

// floor(sqrt(x)) bit by bit from the top: the largest r < 2^32 with r^2 <= x, its
// bits set greedily; a fixed count of branch-free steps, the same for every value.
inline uint64_t SquareRootBits(uint64_t x) {
  uint64_t r = 0;
  for (int b = 31; b >= 0; --b) {
    const uint64_t t = r | (uint64_t{1} << b);
    r = t * t <= x ? t : r;  // t < 2^32: the square fits
  }
  return r;
}

inline void SquareRootsLoops(const uint64_t* v, int64_t n, uint64_t* root) {
  for (int64_t i = 0; i < n; ++i) root[i] = SquareRootBits(v[i]);
}

// AdamMoments (kernels.h): RoundShift, Saturate and MovingAverageQ30 (fixed_point.h)
// written out, so that the compiler vectorises them for each level.
inline void AdamMomentsLoops(const int64_t* g, int64_t n, int g_shift, int64_t c1, int64_t c2, int root_shift,
                             int64_t* m, int64_t* v, uint64_t* root_input) {
  const LoopShift to_reference = MakeLoopShift(g_shift);
  constexpr int64_t kLimit = int64_t{1} << 31, kLow = (int64_t{1} << 30) - 1, kHalf = int64_t{1} << 29;
  const uint64_t shifted_below = uint64_t{1} << (62 - root_shift);
  for (int64_t i = 0; i < n; ++i) {
    int64_t gi = (g[i] * to_reference.scale + to_reference.half) >> to_reference.right;
    gi = gi < -kLimit ? -kLimit : (gi > kLimit ? kLimit : gi);
    const int64_t dm = gi * 65536 - m[i], dv = gi * gi - v[i];
    m[i] += c1 * (dm >> 30) + ((c1 * (dm & kLow) + kHalf) >> 30);
    v[i] += c2 * (dv >> 30) + ((c2 * (dv & kLow) + kHalf) >> 30);
    const uint64_t vi = static_cast<uint64_t>(v[i]);
    root_input[i] = vi < shifted_below ? vi << root_shift : vi;
  }
}

}  // namespace
}  // namespace nanotune::quant
