#pragma once
// Markdown (GitHub) tables for experiment summaries, padded so that the raw text
// reads as a table too.

#include <string>
#include <string_view>
#include <vector>

namespace nanotune::report {

enum class Align { kLeft, kRight, kCenter };

struct MarkdownTable {
  std::vector<std::string> header;
  std::vector<Align> align;  // per column; missing entries are kLeft
  std::vector<std::vector<std::string>> rows;

  // Throws std::invalid_argument when a row's cell count differs from the header's.
  std::string ToString() const;
};

// A cell's text with '|' escaped and line breaks turned into spaces.
std::string MarkdownCell(std::string_view text);

// "0.271 ± 0.034" (the mean and the 95% half width) with `digits` decimals.
std::string FormatMeanInterval(double mean, double half_width, int digits = 3);
// The shortest form of a setting's value ("%g": 0.5, 4, 128).
std::string FormatShort(double value);
// A number with `digits` decimals ("-" for NaN).
std::string FormatNumber(double value, int digits = 3);

}  // namespace nanotune::report
