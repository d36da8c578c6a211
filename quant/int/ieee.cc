#include "quant/int/ieee.h"

#include <cstdio>
#include <stdexcept>

#include "quant/int/fixed_point.h"

namespace nanotune::quant {
namespace {

std::string Hex(uint64_t bits) {
  char text[24];
  std::snprintf(text, sizeof text, "0x%016llx", static_cast<unsigned long long>(bits));
  return text;
}

[[noreturn]] void Refuse(const std::string& what, uint64_t bits, const std::string& why) {
  throw std::invalid_argument(what + ": the value with IEEE bits " + Hex(bits) + " " + why);
}

struct Unpacked {
  bool negative;
  int biased_exponent;  // 0: zero or subnormal, 2047: infinity or NaN
  uint64_t fraction;    // the 52 stored bits
};

Unpacked Unpack(uint64_t bits) {
  return {(bits >> 63) != 0, static_cast<int>((bits >> 52) & 0x7ff), bits & ((uint64_t{1} << 52) - 1)};
}

// |v| as significand 2^exponent; zero gives significand 0.
PositiveDouble Magnitude(const Unpacked& u) {
  if (u.biased_exponent == 0) return {u.fraction, -1074};  // subnormal or zero
  return {u.fraction | (uint64_t{1} << 52), u.biased_exponent - 1075};
}

}  // namespace

int64_t FixedFromDoubleBits(uint64_t bits, int fraction_bits, const std::string& what) {
  const Unpacked u = Unpack(bits);
  if (u.biased_exponent == 2047) Refuse(what, bits, "is not finite");
  const PositiveDouble m = Magnitude(u);
  const int shift = m.exponent + fraction_bits;  // |v| 2^f = significand 2^shift
  uint64_t magnitude = 0;
  if (m.significand == 0 || shift < -54) {
    magnitude = 0;  // below a quarter of a unit: rounds to 0
  } else if (shift < 0) {
    // Ties away from zero: add half a unit of the kept part, truncate.
    magnitude = (m.significand + (uint64_t{1} << (-shift - 1))) >> -shift;
  } else {
    if (shift + BitLength(m.significand) > 62) Refuse(what, bits, "is too large for the fixed-point format");
    magnitude = m.significand << shift;
  }
  if (magnitude >= (uint64_t{1} << 62)) Refuse(what, bits, "is too large for the fixed-point format");
  return u.negative ? -static_cast<int64_t>(magnitude) : static_cast<int64_t>(magnitude);
}

int32_t Fixed32FromDoubleBits(uint64_t bits, int fraction_bits, const std::string& what) {
  const int64_t v = FixedFromDoubleBits(bits, fraction_bits, what);
  if (v < INT32_MIN || v > INT32_MAX) Refuse(what, bits, "does not fit 32 bits at 2^-" + std::to_string(fraction_bits));
  return static_cast<int32_t>(v);
}

uint64_t BernoulliThreshold53(uint64_t probability_bits, const std::string& what) {
  const Unpacked u = Unpack(probability_bits);
  if (u.biased_exponent == 2047 && u.fraction != 0) Refuse(what, probability_bits, "is not a number");
  constexpr uint64_t kOne = uint64_t{1} << 53;
  if (u.negative || (u.biased_exponent == 0 && u.fraction == 0)) return 0;  // p <= 0: never
  if (u.biased_exponent == 2047) return kOne;                              // +infinity: always
  const PositiveDouble m = Magnitude(u);
  const int shift = m.exponent + 53;  // p 2^53 = significand 2^shift
  if (shift >= 0) return shift + BitLength(m.significand) > 54 ? kOne : std::min(kOne, m.significand << shift);
  if (shift < -53) return 1;  // 0 < p 2^53 < 1: ceil is 1
  const uint64_t floor = m.significand >> -shift;
  const bool exact = (m.significand & ((uint64_t{1} << -shift) - 1)) == 0;
  return std::min(kOne, floor + (exact ? 0 : 1));
}

PositiveDouble DecodePositiveDouble(uint64_t bits, const std::string& what) {
  const Unpacked u = Unpack(bits);
  if (u.biased_exponent == 2047) Refuse(what, bits, "is not finite");
  if (u.negative || (u.biased_exponent == 0 && u.fraction == 0)) Refuse(what, bits, "is not positive");
  return Magnitude(u);
}

NonNegativeFloat DecodeNonNegativeFloat(uint32_t bits, const std::string& what) {
  const int biased_exponent = static_cast<int>((bits >> 23) & 0xff);
  const uint32_t fraction = bits & 0x7fffffu;
  if (biased_exponent == 255) Refuse(what, bits, "is not finite");
  if ((bits >> 31) != 0 && (bits << 1) != 0) Refuse(what, bits, "is negative");
  if (biased_exponent == 0) return {fraction, -149};
  return {fraction | 0x800000u, biased_exponent - 150};
}

}  // namespace nanotune::quant
