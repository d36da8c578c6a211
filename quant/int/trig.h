#pragma once
// Integer sine and cosine (CORDIC, rotation mode) and angle wrapping for the
// fixed-point losses. Angles are Q16 radians (int32), results Q30.

#include <cstdint>

namespace nanotune::quant {

inline constexpr int kPoseFractionBits = 16;         // poses: Q16 metres and radians
inline constexpr int32_t kPiQ16 = 205887;            // round(pi * 2^16)
inline constexpr int64_t kPiQ30 = 3373259426;        // round(pi * 2^30)
inline constexpr int32_t kOneQ30 = 1 << 30;

struct SinCos {
  int32_t sin;  // Q30
  int32_t cos;  // Q30
};

// sin and cos of a Q16 angle (any value), error below 2^-28 in Q30 terms plus the
// angle's own Q16 resolution.
SinCos SinCosQ16(int32_t angle_q16);

// Wraps a Q16 angle into (-pi, pi] (pi = kPiQ16).
int32_t WrapAngleQ16(int64_t angle_q16);

}  // namespace nanotune::quant
