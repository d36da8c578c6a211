#pragma once
// CSV as RFC 4180 has it: fields holding a comma, a quote or a line break are
// quoted, quotes doubled. Reading accepts the same, so results survive a round trip
// whatever a label or message contains.

#include <string>
#include <string_view>
#include <vector>

#include "core/util/atomic_file.h"

namespace nanotune {

using CsvRow = std::vector<std::string>;

// One field, quoted when needed.
std::string CsvField(std::string_view field);
// One line: fields joined by commas, ending in '\n'.
std::string CsvLine(const CsvRow& fields);

struct CsvTable {
  CsvRow header;
  std::vector<CsvRow> rows;
  // Lines that could not be parsed (an unterminated quote at the end of the text, e.g.
  // a write cut short) or whose field count differs from the header's: dropped.
  int dropped_lines = 0;
  // Of those, the complete lines (ended by a line break, so not a write cut short) whose
  // field count differs from the header's: the line number of each (the header is 1).
  // A file that must not lose rows (results.csv) refuses them instead of dropping them.
  std::vector<int> wrong_width_lines;
  // The line number where each of `rows` starts (a quoted field may span lines).
  std::vector<int> row_lines;

  // Index of a header column; throws std::invalid_argument naming it when absent.
  int Column(std::string_view name) const;
};

// Parses CSV text whose first record is the header.
CsvTable ParseCsv(std::string_view text);
// Reads a CSV file; throws std::runtime_error naming the path when it cannot be read.
CsvTable ReadCsv(const std::string& path);

// Writes header + rows to `path` through an AtomicFile, so that a reader never sees
// half a file. Throws std::runtime_error naming the path on failure.
void WriteCsvAtomically(const std::string& path, const CsvTable& table, Overwrite overwrite = Overwrite::kYes);

// Appends rows to a file in one write and flushes: after a crash mid-write, the line
// cut short is dropped by ParseCsv (it has too few fields or no final '\n').
void AppendCsvRows(const std::string& path, const std::vector<CsvRow>& rows);

}  // namespace nanotune
