#pragma once
// Fixed-point values from IEEE 754 bit patterns, in integer arithmetic: how the
// integer (GAP8) path takes in the numbers the host reads from files and options
// (poses and odometry of a log, learning rate, loss weight, augmentation ranges)
// without a floating-point instruction. The host hands over std::bit_cast bits; the
// conversion is exact up to the one stated rounding.

#include <cstdint>
#include <string>

namespace nanotune::quant {

// round(v 2^fraction_bits) for the double v with IEEE bits `bits`: to nearest, ties
// away from zero, i.e. exactly std::llround(v * 2^fraction_bits) (the product by a
// power of two is exact in double). Throws std::invalid_argument naming `what` and
// the value's bits for a NaN, an infinity or a result of 2^62 or more in magnitude.
int64_t FixedFromDoubleBits(uint64_t bits, int fraction_bits, const std::string& what);

// The same into int32 (a Q16 pose component, say); throws naming `what` when the
// result does not fit.
int32_t Fixed32FromDoubleBits(uint64_t bits, int fraction_bits, const std::string& what);

// The threshold t with `(word >> 11) < t` exactly when the float path's Bernoulli(p)
// (data::SeededRandom: (word >> 11) 2^-53 < p) is true for the same 64-bit word:
// t = ceil(p 2^53), clamped to [0, 2^53]. Throws for a NaN.
uint64_t BernoulliThreshold53(uint64_t probability_bits, const std::string& what);

// A positive finite double as significand 2^exponent (significand < 2^53, exact).
// Throws naming `what` for zero, a negative value, a NaN or an infinity.
struct PositiveDouble {
  uint64_t significand = 0;
  int exponent = 0;
};
PositiveDouble DecodePositiveDouble(uint64_t bits, const std::string& what);

// A non-negative finite float32 as significand 2^exponent (significand < 2^24, exact;
// zero gives significand 0). Throws naming `what` for a negative value, a NaN or an
// infinity.
struct NonNegativeFloat {
  uint32_t significand = 0;
  int exponent = 0;
};
NonNegativeFloat DecodeNonNegativeFloat(uint32_t bits, const std::string& what);

}  // namespace nanotune::quant
