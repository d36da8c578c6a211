#include "core/util/csv.h"

#include <cstdio>
#include <filesystem>
#include <fstream>
#include <sstream>
#include <stdexcept>

#include "core/util/atomic_file.h"

namespace nanotune {

std::string CsvField(std::string_view field) {
  if (field.find_first_of(",\"\r\n") == std::string_view::npos) return std::string(field);
  std::string quoted = "\"";
  for (char c : field) {
    if (c == '"') quoted += '"';
    quoted += c;
  }
  quoted += '"';
  return quoted;
}

std::string CsvLine(const CsvRow& fields) {
  std::string line;
  for (size_t k = 0; k < fields.size(); ++k) {
    if (k > 0) line += ',';
    line += CsvField(fields[k]);
  }
  line += '\n';
  return line;
}

int CsvTable::Column(std::string_view name) const {
  for (size_t k = 0; k < header.size(); ++k) {
    if (header[k] == name) return static_cast<int>(k);
  }
  throw std::invalid_argument("CSV has no column '" + std::string(name) + "'");
}

CsvTable ParseCsv(std::string_view text) {
  std::vector<CsvRow> records;
  std::vector<int> record_lines;  // where each record starts
  CsvRow record;
  std::string field;
  bool in_quotes = false;
  bool record_started = false;
  int line = 1, record_line = 1;
  for (size_t k = 0; k < text.size(); ++k) {
    const char c = text[k];
    if (in_quotes) {
      if (c == '\n') ++line;
      if (c == '"') {
        if (k + 1 < text.size() && text[k + 1] == '"') {
          field += '"';
          ++k;
        } else {
          in_quotes = false;
        }
      } else {
        field += c;
      }
      continue;
    }
    if (c == '"') {
      in_quotes = true;
      record_started = true;
    } else if (c == ',') {
      record.push_back(std::move(field));
      field.clear();
      record_started = true;
    } else if (c == '\n' || c == '\r') {
      if (c == '\r' && k + 1 < text.size() && text[k + 1] == '\n') ++k;
      if (record_started || !field.empty()) {
        record.push_back(std::move(field));
        records.push_back(std::move(record));
        record_lines.push_back(record_line);
      }
      field.clear();
      record.clear();
      record_started = false;
      record_line = ++line;
    } else {
      field += c;
      record_started = true;
    }
  }
  CsvTable table;
  if (in_quotes) {
    ++table.dropped_lines;  // an unterminated quoted field: the text was cut short
  } else if (record_started || !field.empty()) {
    // A last line without '\n' was cut short too (AppendCsvRows always ends lines).
    ++table.dropped_lines;
  }
  if (records.empty()) return table;
  table.header = std::move(records.front());
  for (size_t k = 1; k < records.size(); ++k) {
    if (records[k].size() == table.header.size()) {
      table.rows.push_back(std::move(records[k]));
      table.row_lines.push_back(record_lines[k]);
    } else {
      ++table.dropped_lines;
      table.wrong_width_lines.push_back(record_lines[k]);
    }
  }
  return table;
}

CsvTable ReadCsv(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot read " + path);
  std::ostringstream text;
  text << in.rdbuf();
  return ParseCsv(text.str());
}

void WriteCsvAtomically(const std::string& path, const CsvTable& table, Overwrite overwrite) {
  std::string text = CsvLine(table.header);
  for (const CsvRow& row : table.rows) text += CsvLine(row);
  WriteFileAtomically(path, text, overwrite);
}

void AppendCsvRows(const std::string& path, const std::vector<CsvRow>& rows) {
  std::string line;
  for (const CsvRow& row : rows) line += CsvLine(row);
  std::FILE* file = std::fopen(path.c_str(), "ab");
  if (file == nullptr) throw std::runtime_error("cannot append to " + path);
  const bool ok = std::fwrite(line.data(), 1, line.size(), file) == line.size() && std::fflush(file) == 0;
  if (std::fclose(file) != 0 || !ok) throw std::runtime_error("appending to " + path + " failed");
}

}  // namespace nanotune
