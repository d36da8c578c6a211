#pragma once
// Sizes and durations as people type them on the command line, and back.

#include <cstdint>
#include <string>
#include <string_view>

namespace nanotune::gapmodel {

// "8MiB", "512kB", "1.5MB", "4096", "64 KiB": decimal (kB, MB, GB = 1000^n) and
// binary (KiB, MiB, GiB = 1024^n) units, case-sensitive except that "k"/"K" are both
// accepted for kilo; a plain number is bytes. Throws std::invalid_argument naming the
// value for anything else, a negative size or a fraction of a byte.
int64_t ParseBytes(std::string_view text);

// "60s", "2min", "1.5h", "90": seconds for a plain number; units ms, s, min, h.
// Throws std::invalid_argument naming the value.
double ParseDuration(std::string_view text);

// "1,234,567 B" style, and a short human form: "7.1 MiB", "512.0 KiB", "800 B".
std::string FormatByteCount(int64_t bytes);
std::string FormatBytesShort(int64_t bytes);
// "2:03", "86:51": minutes:seconds, as Table II prints times.
std::string FormatClock(double seconds);

}  // namespace nanotune::gapmodel
