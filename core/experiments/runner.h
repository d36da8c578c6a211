#pragma once
// Runs an experiment's grid over subjects x folds: loads the field flights and the
// start model, draws the folds, fine-tunes and evaluates each run, appends its rows
// to OUT/<experiment>/results.csv (skipping runs already there), prints progress with
// an ETA, and finally writes the summaries and figures (core/experiments/summary.h).

#include <cstdint>
#include <iosfwd>
#include <string>
#include <vector>

#include "core/experiments/experiment.h"

namespace nanotune::experiments {

// The paper's protocol (Sec. "Experiment setup").
struct Protocol {
  double segment_s = 128.0;            // fine-tune segment per fold
  int gap_frames = 100;                // discarded on each side of it
  int folds = 3;
  double max_finetune_fraction = 0.75;
};

struct RunnerOptions {
  std::string data_dir;                // holds field_subject<N>.lcmlog
  std::string out_dir;                 // OUT; the experiment writes OUT/<experiment>/
  std::string model_path;              // the sim-pretrained start model
  std::string real_world_model_path;   // table1's real-world Frontnet ("" = none)
  std::vector<int> subjects = {1, 2, 3};
  Protocol protocol;
  int epochs = 5;
  int batch_size = 32;
  uint64_t seed = 0;
  int threads = 2;
  bool training_progress = false;      // the trainer's own per-batch line
  std::ostream* log = nullptr;         // progress; nullptr = std::cerr
};

struct RunnerReport {
  int planned = 0;   // runs in the grid x subjects x folds
  int reused = 0;    // already in results.csv
  int executed = 0;  // run now (including those skipped as impossible)
  int skipped = 0;   // impossible for this flight (reason in the CSV and the log)
  std::string results_csv;
};

// The flight of a subject: DATA/field_subject<N>.lcmlog.
std::string SubjectFlightPath(const std::string& data_dir, int subject);

// Checks what the runner needs before any work: the data folder, every subject's
// flight, the model files. Throws std::invalid_argument naming the missing file.
void CheckInputs(const RunnerOptions& options);

RunnerReport RunExperiment(const Experiment& experiment, const RunnerOptions& options);

// "1h02m", "3m05s", "12.3s".
std::string FormatDuration(double seconds);

}  // namespace nanotune::experiments
