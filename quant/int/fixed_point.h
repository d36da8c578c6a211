#pragma once
// The integer primitives every kernel of the GAP8 path is written with: rounding
// shifts, saturation, exact integer square root, rounded division and the dynamic
// power-of-two normalisation of error tensors. docs/quant.md states each rule; no
// floating point anywhere (a test disassembles the library).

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

// Rounded quotient n / d (d != 0): to nearest, ties away from zero. Operands below
// 2^62 in magnitude take 64-bit division (one instruction; a 128-bit one is a library
// call several times slower), with the same result.
constexpr int128 DivRound(int128 n, int128 d) {
  if (d < 0) {
    n = -n;
    d = -d;
  }
  constexpr int128 kSmall = int128{1} << 62;
  if (n > -kSmall && n < kSmall && d < kSmall) {
    const int64_t n64 = static_cast<int64_t>(n), d64 = static_cast<int64_t>(d);
    return n64 >= 0 ? (n64 + d64 / 2) / d64 : -((-n64 + d64 / 2) / d64);
  }
  return n >= 0 ? (n + d / 2) / d : -((-n + d / 2) / d);
}

// Division by a divisor fixed over many dividends, as Adam's bias corrections are over
// a tensor: the quotient is estimated from the high half of n floor((2^64 - 1) / d),
// which is at most a few short and never over, and corrected exactly. A multiply
// takes 3 cycles where x86's 64-bit divide takes 15 to 40 (GAP8 has no divider).
class Reciprocal64 {
 public:
  explicit constexpr Reciprocal64(uint64_t d) : d_(d), m_(~uint64_t{0} / d) {}
  constexpr uint64_t divisor() const { return d_; }
  // floor(n / d), and n mod d in *remainder.
  constexpr uint64_t Divide(uint64_t n, uint64_t* remainder) const {
    uint64_t q = static_cast<uint64_t>((static_cast<uint128>(n) * m_) >> 64);
    uint64_t r = n - q * d_;
    while (r >= d_) {
      ++q;
      r -= d_;
    }
    *remainder = r;
    return q;
  }

 private:
  uint64_t d_, m_;
};

// DivRound(n 2^shift, d) for 0 < d < 2^(63 - shift), shift < 63: with |n| = q d + r,
// it is q 2^shift + DivRound(r 2^shift, d) in magnitude, where r 2^shift fits 64 bits:
// two 64-bit divisions (by reciprocal) for a quotient whose 128-bit dividend would
// need a library call.
constexpr int128 DivRoundShifted(int64_t n, int shift, const Reciprocal64& d) {
  const uint64_t magnitude = n < 0 ? uint64_t(0) - uint64_t(n) : uint64_t(n);
  uint64_t r = 0, unused = 0;
  const uint64_t q = d.Divide(magnitude, &r);
  const uint64_t low = d.Divide((r << shift) + d.divisor() / 2, &unused);
  const int128 result = (static_cast<int128>(q) << shift) + static_cast<int128>(low);
  return n < 0 ? -result : result;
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
