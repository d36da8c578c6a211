#include "gapmodel/units.h"

#include <cctype>
#include <charconv>
#include <cmath>
#include <cstdio>
#include <stdexcept>
#include <utility>
#include <vector>

namespace nanotune::gapmodel {

namespace {

// Splits "1.5 MiB" into 1.5 and "MiB"; throws if there is no leading number.
std::pair<double, std::string> SplitNumberAndUnit(std::string_view text, std::string_view what) {
  const std::string value(text);
  std::size_t start = 0;
  while (start < value.size() && std::isspace(static_cast<unsigned char>(value[start]))) ++start;
  double number = 0;
  const char* begin = value.data() + start;
  const char* end = value.data() + value.size();
  const auto [ptr, ec] = std::from_chars(begin, end, number);
  if (ec != std::errc() || ptr == begin || !std::isfinite(number)) {
    throw std::invalid_argument("invalid " + std::string(what) + " '" + value + "': expected a number and a unit");
  }
  std::string unit(ptr, end);
  while (!unit.empty() && std::isspace(static_cast<unsigned char>(unit.front()))) unit.erase(0, 1);
  while (!unit.empty() && std::isspace(static_cast<unsigned char>(unit.back()))) unit.pop_back();
  return {number, unit};
}

}  // namespace

int64_t ParseBytes(std::string_view text) {
  static const std::vector<std::pair<std::string, double>> units = {
      {"", 1},          {"B", 1},          {"kB", 1e3},       {"KB", 1e3},     {"MB", 1e6},
      {"GB", 1e9},      {"KiB", 1024.0},   {"kiB", 1024.0},   {"MiB", 1048576.0}, {"GiB", 1073741824.0}};
  const auto [number, unit] = SplitNumberAndUnit(text, "size");
  for (const auto& [name, factor] : units) {
    if (unit != name) continue;
    const double bytes = number * factor;
    if (bytes < 0) throw std::invalid_argument("invalid size '" + std::string(text) + "': negative");
    if (bytes != std::floor(bytes)) {
      throw std::invalid_argument("invalid size '" + std::string(text) + "': not a whole number of bytes");
    }
    if (bytes > 9.0e18) throw std::invalid_argument("invalid size '" + std::string(text) + "': too large");
    return static_cast<int64_t>(bytes);
  }
  throw std::invalid_argument("invalid size '" + std::string(text) + "': unknown unit '" + unit +
                              "' (use B, kB, MB, GB, KiB, MiB or GiB)");
}

double ParseDuration(std::string_view text) {
  static const std::vector<std::pair<std::string, double>> units = {
      {"", 1}, {"s", 1}, {"ms", 1e-3}, {"min", 60}, {"m", 60}, {"h", 3600}};
  const auto [number, unit] = SplitNumberAndUnit(text, "duration");
  for (const auto& [name, factor] : units) {
    if (unit != name) continue;
    if (number < 0) throw std::invalid_argument("invalid duration '" + std::string(text) + "': negative");
    return number * factor;
  }
  throw std::invalid_argument("invalid duration '" + std::string(text) + "': unknown unit '" + unit +
                              "' (use ms, s, min or h)");
}

std::string FormatByteCount(int64_t bytes) {
  // Built forwards rather than with string::insert, which trips GCC 12's -Wrestrict.
  const std::string digits = std::to_string(bytes < 0 ? -bytes : bytes);
  std::string out = bytes < 0 ? "-" : "";
  for (std::size_t i = 0; i < digits.size(); ++i) {
    if (i > 0 && (digits.size() - i) % 3 == 0) out += ',';
    out += digits[i];
  }
  return out + " B";
}

std::string FormatBytesShort(int64_t bytes) {
  char buffer[32];
  const double b = static_cast<double>(bytes);
  if (bytes < 1024) {
    std::snprintf(buffer, sizeof buffer, "%lld B", static_cast<long long>(bytes));
  } else if (bytes < 1024 * 1024) {
    std::snprintf(buffer, sizeof buffer, "%.1f KiB", b / 1024);
  } else {
    std::snprintf(buffer, sizeof buffer, "%.2f MiB", b / (1024.0 * 1024));
  }
  return buffer;
}

std::string FormatClock(double seconds) {
  const long long total = std::llround(seconds);
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, "%lld:%02lld", total / 60, total % 60);
  return buffer;
}

}  // namespace nanotune::gapmodel
