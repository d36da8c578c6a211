#include "quant/int/trig.h"

#include "quant/int/fixed_point.h"

namespace nanotune::quant {
namespace {

// round(atan(2^-i) * 2^30), i = 0..30.
constexpr int64_t kAtanQ30[31] = {843314857, 497837829, 263043837, 133525159, 67021687, 33543516, 16775851,
                                  8388437,   4194283,   2097149,   1048576,   524288,    262144,   131072,
                                  65536,     32768,     16384,     8192,      4096,      2048,     1024,
                                  512,       256,       128,       64,        32,        16,       8,
                                  4,         2,         1};
// round(prod_i 1 / sqrt(1 + 2^-2i) * 2^30): the CORDIC gain's inverse.
constexpr int64_t kCordicGainQ30 = 652032874;

}  // namespace

int32_t WrapAngleQ16(int64_t angle) {
  const int64_t two_pi = 2 * int64_t{kPiQ16};
  angle %= two_pi;  // C++: sign of the dividend, so angle is in (-2pi, 2pi)
  if (angle > kPiQ16) angle -= two_pi;
  if (angle <= -kPiQ16) angle += two_pi;
  return static_cast<int32_t>(angle);
}

SinCos SinCosQ16(int32_t angle_q16) {
  // Reduce to [-pi/2, pi/2] (CORDIC converges for |angle| < 1.74), remembering a
  // half-turn: sin(a + pi) = -sin(a), cos(a + pi) = -cos(a).
  // Reduce in Q30, where pi is exact to 2^-31 (the Q16 pi would be 6e-6 off per turn).
  int64_t z = (int64_t{angle_q16} << 14) % (2 * kPiQ30);
  if (z > kPiQ30) z -= 2 * kPiQ30;
  if (z < -kPiQ30) z += 2 * kPiQ30;
  bool flip = false;
  if (z > kPiQ30 / 2) {
    z -= kPiQ30;
    flip = true;
  } else if (z < -kPiQ30 / 2) {
    z += kPiQ30;
    flip = true;
  }
  int64_t x = kCordicGainQ30, y = 0;
  for (int i = 0; i < 31; ++i) {
    const int64_t dx = y >> i, dy = x >> i;
    if (z >= 0) {
      x -= dx;
      y += dy;
      z -= kAtanQ30[i];
    } else {
      x += dx;
      y -= dy;
      z += kAtanQ30[i];
    }
  }
  if (flip) {
    x = -x;
    y = -y;
  }
  x = Saturate<int64_t>(x, -kOneQ30, kOneQ30);
  y = Saturate<int64_t>(y, -kOneQ30, kOneQ30);
  return {static_cast<int32_t>(y), static_cast<int32_t>(x)};
}

}  // namespace nanotune::quant
