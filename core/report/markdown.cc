#include "core/report/markdown.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>

namespace nanotune::report {
namespace {

// Display width: UTF-8 continuation bytes take no column ("±").
size_t DisplayWidth(const std::string& text) {
  size_t width = 0;
  for (unsigned char c : text) width += (c & 0xC0) != 0x80;
  return width;
}

std::string Pad(const std::string& text, size_t width, Align align) {
  const size_t missing = width - std::min(width, DisplayWidth(text));
  switch (align) {
    case Align::kRight:
      return std::string(missing, ' ') + text;
    case Align::kCenter:
      return std::string(missing / 2, ' ') + text + std::string(missing - missing / 2, ' ');
    case Align::kLeft:
      break;
  }
  return text + std::string(missing, ' ');
}

}  // namespace

std::string MarkdownCell(std::string_view text) {
  std::string cell;
  for (char c : text) {
    if (c == '|') {
      cell += "\\|";
    } else if (c == '\n' || c == '\r') {
      cell += ' ';
    } else {
      cell += c;
    }
  }
  return cell;
}

std::string MarkdownTable::ToString() const {
  const size_t columns = header.size();
  std::vector<std::vector<std::string>> cells;
  cells.reserve(rows.size() + 1);
  cells.emplace_back();
  for (const auto& h : header) cells.back().push_back(MarkdownCell(h));
  for (size_t r = 0; r < rows.size(); ++r) {
    if (rows[r].size() != columns) {
      throw std::invalid_argument("markdown table row " + std::to_string(r) + " has " +
                                  std::to_string(rows[r].size()) + " cells, the header " +
                                  std::to_string(columns));
    }
    cells.emplace_back();
    for (const auto& cell : rows[r]) cells.back().push_back(MarkdownCell(cell));
  }
  std::vector<size_t> width(columns, 3);
  for (const auto& row : cells) {
    for (size_t c = 0; c < columns; ++c) width[c] = std::max(width[c], DisplayWidth(row[c]));
  }
  auto align_of = [&](size_t c) { return c < align.size() ? align[c] : Align::kLeft; };
  std::string out;
  auto emit_row = [&](const std::vector<std::string>& row) {
    out += "|";
    for (size_t c = 0; c < columns; ++c) {
      // Appended piece by piece: GCC 12 reports a false -Wrestrict for " " + std::string.
      out += ' ';
      out += Pad(row[c], width[c], align_of(c));
      out += " |";
    }
    out += "\n";
  };
  emit_row(cells.front());
  out += "|";
  for (size_t c = 0; c < columns; ++c) {
    std::string rule(width[c], '-');
    if (align_of(c) == Align::kRight) rule.back() = ':';
    if (align_of(c) == Align::kCenter) rule.front() = rule.back() = ':';
    out += ' ';
    out += rule;
    out += " |";
  }
  out += "\n";
  for (size_t r = 1; r < cells.size(); ++r) emit_row(cells[r]);
  return out;
}

std::string FormatShort(double value) {
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%g", value);
  return buffer;
}

std::string FormatNumber(double value, int digits) {
  if (std::isnan(value)) return "-";
  char buffer[64];
  std::snprintf(buffer, sizeof(buffer), "%.*f", digits, value);
  return buffer;
}

std::string FormatMeanInterval(double mean, double half_width, int digits) {
  if (std::isnan(mean)) return "-";
  return FormatNumber(mean, digits) + " ± " + FormatNumber(half_width, digits);
}

}  // namespace nanotune::report
