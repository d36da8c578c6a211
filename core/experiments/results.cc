#include "core/experiments/results.h"

#include <cmath>
#include <cstdio>
#include <filesystem>
#include <optional>
#include <stdexcept>

#include "core/util/atomic_file.h"

namespace nanotune::experiments {
namespace {

// The settings and context columns (the resume key), then the outcome columns.
const CsvRow kKeyColumns = {"experiment", "model",     "inputs",     "trained_on", "method", "labels",
                                    "set_size",   "size",      "rate_hz",    "dt_s",       "epochs", "lr",
                                    "lambda_sc",  "segment_s", "gap_frames", "seed",       "fold",   "subject"};
const CsvRow kOutcomeColumns = {
    "test_subject", "status", "segment_begin", "finetune_frames", "test_frames", "mae_x",   "mae_y",
    "mae_z",        "mae_phi", "mae",          "r2_x",            "r2_y",        "r2_z",    "r2_phi",
    "r2",           "degenerate", "spread_ratio", "note"};

CsvRow KeyFields(const RunSettings& s, const RunContext& c) {
  return {c.experiment,
          c.model,
          c.inputs,
          s.start == StartModel::kRealWorld ? "real" : "sim",
          s.finetune ? std::string(nn::ToString(s.method)) : "none",
          s.finetune ? data::ToString(s.labels) : "-",
          std::to_string(s.set_size),
          std::to_string(s.size),
          FormatValue(s.rate_hz),
          FormatValue(s.dt_s),
          std::to_string(s.epochs),
          FormatValue(s.lr),
          FormatValue(s.lambda_sc),
          FormatValue(c.segment_s),
          std::to_string(c.gap_frames),
          std::to_string(c.seed),
          std::to_string(c.fold),
          std::to_string(c.subject)};
}

double ParseDouble(const std::string& text, const std::string& column) {
  if (text == "nan" || text == "-nan") return std::nan("");
  try {
    size_t used = 0;
    const double value = std::stod(text, &used);
    if (used == text.size()) return value;
  } catch (const std::exception&) {
  }
  throw std::invalid_argument("results.csv column " + column + ": '" + text + "' is not a number");
}

// results.csv as a whole, through the project's atomic writer (a reader never sees half).
void WriteTable(const std::string& path, const CsvTable& table) {
  std::string text = CsvLine(table.header);
  for (const CsvRow& row : table.rows) text += CsvLine(row);
  WriteFileAtomically(path, text, Overwrite::kYes);
}

int ParseInt(const std::string& text, const std::string& column) {
  const double value = ParseDouble(text, column);
  if (value != std::floor(value)) throw std::invalid_argument("results.csv column " + column + ": '" + text + "' is not an integer");
  return static_cast<int>(value);
}

// The header alone, as a table to fill.
CsvTable EmptyResults() {
  CsvTable table;
  table.header = ResultColumns();
  return table;
}

// What makes a parsed row unusable for a summary, or nullopt. An "ok" row holds a
// finished evaluation: its MAEs are finite and >= 0 (R2 may be NaN or -inf for a test
// part whose labels do not vary).
std::optional<std::string> RowProblem(const RunRow& row) {
  if (row.status != "ok" && row.status != "skipped") {
    return "status '" + row.status + "' is neither ok nor skipped";
  }
  if (!row.ok()) return std::nullopt;
  const char* names[] = {"mae_x", "mae_y", "mae_z", "mae_phi", "mae"};
  const double values[] = {row.mae[0], row.mae[1], row.mae[2], row.mae[3], row.mean_mae};
  for (int k = 0; k < 5; ++k) {
    if (!(std::isfinite(values[k]) && values[k] >= 0.0)) {
      return std::string("column ") + names[k] + " is " + FormatValue(values[k]) +
             " in a row whose status is ok (an MAE is a finite number >= 0)";
    }
  }
  if (row.test_frames < 1) return "column test_frames is " + std::to_string(row.test_frames) + " in an ok row";
  return std::nullopt;
}

}  // namespace

std::string FormatValue(double value) {
  if (std::isnan(value)) return "nan";
  char buffer[40];
  std::snprintf(buffer, sizeof(buffer), "%.10g", value);
  return buffer;
}

const CsvRow& ResultColumns() {
  static const CsvRow columns = [] {
    CsvRow all = kKeyColumns;
    all.insert(all.end(), kOutcomeColumns.begin(), kOutcomeColumns.end());
    return all;
  }();
  return columns;
}

std::string RunKey(const RunSettings& settings, const RunContext& context) {
  std::string key;
  for (const std::string& field : KeyFields(settings, context)) key += field + "|";
  return key;
}

CsvRow ToCsv(const RunRow& row) {
  CsvRow fields = KeyFields(row.settings, row.context);
  const CsvRow outcome = {std::to_string(row.test_subject),
                                  row.status,
                                  std::to_string(row.segment_begin),
                                  std::to_string(row.finetune_frames),
                                  std::to_string(row.test_frames),
                                  FormatValue(row.mae[0]),
                                  FormatValue(row.mae[1]),
                                  FormatValue(row.mae[2]),
                                  FormatValue(row.mae[3]),
                                  FormatValue(row.mean_mae),
                                  FormatValue(row.r2[0]),
                                  FormatValue(row.r2[1]),
                                  FormatValue(row.r2[2]),
                                  FormatValue(row.r2[3]),
                                  FormatValue(row.mean_r2),
                                  row.degenerate ? "1" : "0",
                                  FormatValue(row.spread_ratio),
                                  row.note};
  fields.insert(fields.end(), outcome.begin(), outcome.end());
  return fields;
}

RunRow FromCsv(const CsvTable& table, const CsvRow& fields) {
  auto get = [&](const char* column) -> const std::string& { return fields.at(table.Column(column)); };
  auto number = [&](const char* column) { return ParseDouble(get(column), column); };
  auto integer = [&](const char* column) { return ParseInt(get(column), column); };
  RunRow row;
  RunSettings& s = row.settings;
  s.start = get("trained_on") == "real" ? StartModel::kRealWorld : StartModel::kSimulation;
  s.finetune = get("method") != "none";
  if (s.finetune) {
    s.method = nn::ParseFineTuneMode(get("method"));
    s.labels = data::ParseLabelSetup(get("labels"));
  }
  s.set_size = integer("set_size");
  s.size = integer("size");
  s.rate_hz = number("rate_hz");
  s.dt_s = number("dt_s");
  s.epochs = integer("epochs");
  s.lr = number("lr");
  s.lambda_sc = number("lambda_sc");
  RunContext& c = row.context;
  c.experiment = get("experiment");
  c.model = get("model");
  c.inputs = get("inputs");
  c.segment_s = number("segment_s");
  c.gap_frames = integer("gap_frames");
  c.seed = std::stoull(get("seed"));
  c.fold = integer("fold");
  c.subject = integer("subject");
  row.test_subject = integer("test_subject");
  row.status = get("status");
  row.segment_begin = integer("segment_begin");
  row.finetune_frames = integer("finetune_frames");
  row.test_frames = integer("test_frames");
  const char* mae[] = {"mae_x", "mae_y", "mae_z", "mae_phi"};
  const char* r2[] = {"r2_x", "r2_y", "r2_z", "r2_phi"};
  for (int k = 0; k < 4; ++k) {
    row.mae[k] = number(mae[k]);
    row.r2[k] = number(r2[k]);
  }
  row.mean_mae = number("mae");
  row.mean_r2 = number("r2");
  row.degenerate = get("degenerate") == "1";
  row.spread_ratio = number("spread_ratio");
  row.note = get("note");
  return row;
}

ResultStore::ResultStore(std::string path) : path_(std::move(path)) {
  std::error_code error;
  const auto type = std::filesystem::status(path_, error).type();
  if (type == std::filesystem::file_type::not_found) {
    WriteTable(path_, EmptyResults());
    return;
  }
  if (type != std::filesystem::file_type::regular) {
    throw std::runtime_error(path_ + " is not a regular file (" +
                             (type == std::filesystem::file_type::directory ? "a folder" : "a device or special file") +
                             "); move it away or choose another --out");
  }
  const CsvTable table = ReadCsv(path_);
  if (table.header != ResultColumns()) {
    throw std::runtime_error(path_ + " does not have the columns of this nanotune's results.csv (an older "
                             "version's file?); move it away or choose another --out");
  }
  // Every row is checked before any is used or the file rewritten: a damaged row in the
  // middle was dropped on rewrite, and an "ok" row with mae=nan was reused and failed the
  // summary only at the end. Only a last line cut short by a crash is dropped (below).
  const auto refuse = [&](int row, int line, const std::string& why) {
    throw std::runtime_error(path_ + " row " + std::to_string(row) + " (line " + std::to_string(line) + "): " + why +
                             "; fix or delete that row (its run is then repeated), or choose another --out");
  };
  if (!table.wrong_width_lines.empty()) {
    const int line = table.wrong_width_lines.front();
    refuse(line - 1, line, "it does not have the " + std::to_string(ResultColumns().size()) + " fields of the header");
  }
  for (size_t k = 0; k < table.rows.size(); ++k) {
    const int row_number = table.row_lines[k] - 1;  // data rows count from 1 below the header
    try {
      rows_.push_back(FromCsv(table, table.rows[k]));
    } catch (const std::exception& e) {
      refuse(row_number, table.row_lines[k], e.what());
    }
    if (auto problem = RowProblem(rows_.back())) refuse(row_number, table.row_lines[k], *problem);
    test_subjects_by_key_[RunKey(rows_.back().settings, rows_.back().context)].insert(rows_.back().test_subject);
  }
  dropped_lines_ = table.dropped_lines;
  // Rewrite without a line cut short, so that appended rows start on a fresh line.
  if (dropped_lines_ > 0) WriteTable(path_, table);
}

bool ResultStore::Complete(const std::string& key, const std::set<int>& test_subjects) const {
  const auto it = test_subjects_by_key_.find(key);
  if (it == test_subjects_by_key_.end()) return false;
  for (int subject : test_subjects) {
    if (!it->second.count(subject)) return false;
  }
  return true;
}

void ResultStore::Append(const std::vector<RunRow>& rows) {
  std::vector<CsvRow> lines;
  for (const RunRow& row : rows) lines.push_back(ToCsv(row));
  AppendCsvRows(path_, lines);
  // Kept as the file has them (10 significant digits), so that summaries do not depend
  // on whether a row was computed here, read back on resume, or sent by another rank.
  const CsvTable columns = EmptyResults();
  for (const CsvRow& line : lines) {
    rows_.push_back(FromCsv(columns, line));
    test_subjects_by_key_[RunKey(rows_.back().settings, rows_.back().context)].insert(rows_.back().test_subject);
  }
}

}  // namespace nanotune::experiments

namespace nanotune::experiments {

void ResultStore::Canonicalize(const std::vector<std::string>& order) {
  std::map<std::string, size_t> position;
  for (size_t k = 0; k < order.size(); ++k) position.emplace(order[k], k);
  std::vector<RunRow> others;
  std::vector<std::map<int, RunRow>> planned(order.size());  // by test subject; the last row wins
  for (const RunRow& row : rows_) {
    const auto it = position.find(RunKey(row.settings, row.context));
    if (it == position.end()) {
      others.push_back(row);
    } else {
      planned[it->second].insert_or_assign(row.test_subject, row);
    }
  }
  CsvTable table = EmptyResults();
  std::vector<RunRow> rows = std::move(others);
  for (const auto& run : planned) {
    for (const auto& [test_subject, row] : run) rows.push_back(row);
  }
  for (const RunRow& row : rows) table.rows.push_back(ToCsv(row));
  WriteTable(path_, table);
  rows_ = std::move(rows);
}

}  // namespace nanotune::experiments
