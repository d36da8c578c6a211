#pragma once
// The rows of an experiment's results.csv: one per run and test subject, holding every
// setting of the run, the fold and subjects, a digest of the run's inputs (together
// its resume key), and the metrics. The file is appended after each run, so an
// interrupted experiment resumes where it stopped: runs whose rows are all present
// are not repeated. The file holds no wall-clock time, so the same inputs give the
// same bytes (serial or spread over MPI ranks).

#include <array>
#include <map>
#include <set>
#include <string>
#include <vector>

#include "core/experiments/experiment.h"
#include "core/util/csv.h"

namespace nanotune::experiments {

// What identifies a run besides its RunSettings.
struct RunContext {
  std::string experiment;  // "table1", ...
  std::string model;       // the start model's file name
  // The first 64 bits (hex) of a SHA-256 over the contents of the start model, of the
  // flights the run reads and of the options that change its result without being a
  // column (core/experiments/input_digest.h): a model or flight replaced under the same
  // name makes new runs instead of reusing stale ones.
  std::string inputs;
  double segment_s = 128.0;
  int gap_frames = 100;
  uint64_t seed = 0;
  int fold = 0;
  int subject = 1;
};

struct RunRow {
  RunSettings settings;
  RunContext context;
  int test_subject = 1;
  std::string status = "ok";  // "ok", or "skipped" (the reason in `note`)
  int segment_begin = 0;
  int finetune_frames = 0;
  int test_frames = 0;
  std::array<double, 4> mae{};
  double mean_mae = 0.0;
  std::array<double, 4> r2{};
  double mean_r2 = 0.0;
  bool degenerate = false;
  double spread_ratio = 0.0;  // mean prediction/label spread ratio (1 = healthy)
  std::string note;
  double seconds = 0.0;  // wall-clock time of the run: logged, not written to the file

  bool ok() const { return status == "ok"; }
};

// The header of results.csv.
const CsvRow& ResultColumns();
CsvRow ToCsv(const RunRow& row);
// Throws std::invalid_argument naming the column whose value cannot be parsed.
RunRow FromCsv(const CsvTable& table, const CsvRow& fields);

// The resume key: every setting and the context (experiment, model and input digest,
// protocol, seed, fold, subject) -- not the test subject.
std::string RunKey(const RunSettings& settings, const RunContext& context);

// results.csv of one experiment.
class ResultStore {
 public:
  // Reads `path` when it exists (dropping a last line cut short by a crash, and
  // rewriting the file without it); otherwise creates it with the header. Throws
  // std::runtime_error, before rewriting anything, when `path` is not a regular file,
  // when its header is not ResultColumns(), and naming the row and line of the first row
  // that is unusable: a complete line with the wrong number of fields, a value that
  // does not parse, an unknown status, an "ok" row whose MAE is not a finite number >= 0.
  explicit ResultStore(std::string path);

  // Whether every row of the run -- one per subject in `test_subjects` -- is present.
  bool Complete(const std::string& key, const std::set<int>& test_subjects) const;
  // Appends the rows of one run (all of them in one write) and flushes.
  void Append(const std::vector<RunRow>& rows);
  // Rewrites the file (atomically) in a canonical order: rows of runs not in `order`
  // first, as they were, then the runs of `order` in that order, each run's rows by
  // test subject; a repeated (run, test subject) keeps its last row. So the file does
  // not depend on which run finished first (serial or MPI, resumed or not).
  void Canonicalize(const std::vector<std::string>& order);

  const std::vector<RunRow>& rows() const { return rows_; }
  int dropped_lines() const { return dropped_lines_; }
  const std::string& path() const { return path_; }

 private:
  std::string path_;
  std::vector<RunRow> rows_;
  std::map<std::string, std::set<int>> test_subjects_by_key_;
  int dropped_lines_ = 0;
};

// Formats a number for the CSV: shortest round-trip-safe form ("%.10g"; "nan").
std::string FormatValue(double value);

}  // namespace nanotune::experiments
