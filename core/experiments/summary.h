#pragma once
// What an experiment's runs add up to: per setting (and, for table1, per "evaluated
// on the fine-tune subject" / "on the other subjects"), the mean and 95% confidence
// interval over folds x subjects, written as summary.csv, summary.md and the
// experiment's figures.

#include <array>
#include <iosfwd>
#include <string>
#include <vector>

#include "core/experiments/experiment.h"
#include "core/experiments/results.h"
#include "core/report/statistics.h"

namespace nanotune::experiments {

struct GroupSummary {
  RunSettings settings;
  std::string evaluated_on = "subject";  // "subject" (same as fine-tuned on) or "environment"
  int runs = 0;             // completed runs (subject x fold) in the statistics
  int skipped_runs = 0;     // impossible on that flight
  int degenerate_runs = 0;  // CheckDegeneration fired on any of the run's evaluations
  report::MeanInterval mae;
  report::MeanInterval r2;
  std::array<double, 4> output_mae{};  // means over runs
  std::array<double, 4> output_r2{};
  std::vector<std::string> skip_reasons;  // distinct
};

// Groups rows by setting (and evaluated_on); a run's value is the mean over its rows
// in the group (table1's "environment" averages the other subjects), and the
// interval is over runs. A row repeated (same run and test subject) counts once, the
// last one. Groups come in the order of `experiment.grid`.
std::vector<GroupSummary> Summarize(const Experiment& experiment, const std::vector<RunRow>& rows);

// Writes summary.csv, summary.md and the figures of the experiment into `dir`, and
// names them on `log`.
void WriteSummaries(const Experiment& experiment, const std::vector<RunRow>& rows, const std::string& dir,
                    std::ostream& log);

// A method's name in the paper ("all (w+b)", "bn (w+b)", "fc (w+b)", "all (b)", ...).
std::string PaperMethodName(nn::FineTuneMode method);

}  // namespace nanotune::experiments
