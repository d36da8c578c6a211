#pragma once
// The integer primitives every kernel of the GAP8 path is written with: rounding
// shifts, saturation, exact integer square root, rounded division, Adam's moving
// average and the dynamic power-of-two normalisation of error tensors. docs/quant.md
// states each rule; no floating point anywhere (a test disassembles the library).

#include <algorithm>
#include <cstdint>
#include <limits>
#include <span>

namespace nanotune::quant {

__extension__ typedef __int128 int128;  // GCC and Clang: exact 64 x 64 products
__extension__ typedef unsigned __int128 uint128;

// v * 2^-s rounded to nearest, ties toward +infinity (arithmetic shift); s <= 0 scales
// up exactly. The one rounding rule of the forward and backward passes.
template <typename T>
constexpr T RoundShift(T v, int s) {
  if (s <= 0) return v * (T{1} << -s);
  return (v + (T{1} << (s - 1))) >> s;
}

template <typename T>
constexpr T Saturate(T v, T lo, T hi) {
  return std::min(hi, std::max(lo, v));
}

// Rounded quotient n / d for 0 < d < 2^62 and |n| < 2^62: to nearest, ties away from
// zero, in one 64-bit division.
constexpr int64_t DivRound64(int64_t n, int64_t d) {
  return n >= 0 ? (n + d / 2) / d : -((-n + d / 2) / d);
}

// Rounded quotient n / d (d != 0): to nearest, ties away from zero. Operands below
// 2^62 in magnitude take DivRound64 (one instruction; a 128-bit division is a library
// call several times slower), with the same result.
constexpr int128 DivRound(int128 n, int128 d) {
  if (d < 0) {
    n = -n;
    d = -d;
  }
  constexpr int128 kSmall = int128{1} << 62;
  if (n > -kSmall && n < kSmall && d < kSmall) return DivRound64(static_cast<int64_t>(n), static_cast<int64_t>(d));
  return n >= 0 ? (n + d / 2) / d : -((-n + d / 2) / d);
}

// RoundShift(b m + (2^30 - b) x, 30), the Q30 moving average of Adam's moments, in 64
// bits: it is m + RoundShift(c d, 30) with c = 2^30 - b and d = x - m, and with d split
// at bit 30 into d_high 2^30 + d_low (0 <= d_low < 2^30), c d_high is a whole number of
// 2^30, so only c d_low is rounded. For 0 < c < 2^30, |x - m| < 2^63 and |c (x - m)| <
// 2^93 (Adam's: |x - m| <= 2^48 for m, 2^62 for v). Adam's moments go through a level
// kernel written from it (kernels.h, AdamMoments); tests use this as the reference.
constexpr int64_t MovingAverageQ30(int64_t m, int64_t x, int64_t c) {
  const int64_t d = x - m, d_high = d >> 30, d_low = d & ((int64_t{1} << 30) - 1);
  return m + c * d_high + RoundShift<int64_t>(c * d_low, 30);
}

// Number of bits of |v| (0 for 0).
constexpr int BitLength(uint64_t v) { return v == 0 ? 0 : 64 - __builtin_clzll(v); }

constexpr int BitLength(uint128 v) {
  const uint64_t high = static_cast<uint64_t>(v >> 64);
  return high != 0 ? 64 + BitLength(high) : BitLength(static_cast<uint64_t>(v));
}

// floor(sqrt(v)), exact: Newton's iteration x <- (x + v / x) / 2 from a power of two
// above the root, which descends to the floor and stops there. Adam takes its square
// roots a block at a time through a level kernel (kernels.h, SquareRoots) and comes
// here only for values of 2^64 or more; tests use it as the reference.
constexpr uint64_t ISqrt(uint128 v) {
  if (v == 0) return 0;
  uint128 x = uint128{1} << ((BitLength(v) + 1) / 2);  // > sqrt(v); at most 2^64
  for (;;) {
    const uint128 next = (x + v / x) >> 1;
    if (next >= x) return static_cast<uint64_t>(x);
    x = next;
  }
}

constexpr uint64_t AbsU(int64_t v) { return v < 0 ? uint64_t(0) - uint64_t(v) : uint64_t(v); }

// The right shift that makes a largest |value| of `max_abs` fit in `bits` bits (0 if
// it fits).
constexpr int ShiftToFit(uint64_t max_abs, int bits) { return std::max(0, BitLength(max_abs) - bits); }

// One value of Norm16: v * 2^-shift rounded (RoundShift) into int16 [-32767, 32767].
constexpr int16_t RoundToInt16(int64_t v, int shift) {
  return static_cast<int16_t>(Saturate<int64_t>(RoundShift<int64_t>(v, shift), -32767, 32767));
}

// The right shift that makes the largest |value| fit in `bits` bits (0 if it fits).
inline int NormalisingShift(std::span<const int64_t> values, int bits) {
  uint64_t max_abs = 0;
  for (int64_t v : values) max_abs = std::max(max_abs, AbsU(v));
  return ShiftToFit(max_abs, bits);
}

// Norm16: every value through RoundToInt16 with the shift NormalisingShift(values, 15);
// returns the shift (added to the exponent). The trainer forms the same in parallel
// passes (quant/int/int_trainer.cc).
inline int NormaliseToInt16(std::span<const int64_t> values, int16_t* out) {
  const int shift = NormalisingShift(values, 15);
  for (size_t i = 0; i < values.size(); ++i) out[i] = RoundToInt16(values[i], shift);
  return shift;
}

}  // namespace nanotune::quant
