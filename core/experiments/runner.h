#pragma once
// Runs an experiment's grid over seeds x subjects x folds: loads the field flights and
// the start model, draws the folds, fine-tunes and evaluates each run, appends its rows
// to OUT/<experiment>/results.csv (OUT/<experiment>-<precision>/ for a plugged-in
// RunPrecision; skipping runs already there), prints progress with
// an ETA, and finally writes results.csv in a canonical order, the summaries and the
// figures (core/experiments/summary.h). Given Ranks (MPI), the pending runs are spread
// over the ranks and rank 0 gathers them: the files are the same bytes as a serial run.

#include <cstdint>
#include <functional>
#include <iosfwd>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "core/data/flight.h"
#include "core/experiments/experiment.h"
#include "core/experiments/ranks.h"
#include "core/nn/model.h"
#include "core/train/finetune.h"

namespace nanotune::experiments {

// One run's network, from its start model through fine-tuning to evaluation, in the
// arithmetic of one target: the float (GAP9) path of core/train by default, or one a
// higher module plugs in (apps: quant/'s integer GAP8 path) through RunPrecision.
class RunModel {
 public:
  virtual ~RunModel() = default;
  virtual void FineTune(const data::Flight& flight, std::span<const int> frames,
                        const train::FineTuneOptions& options) = 0;
  virtual train::Evaluation Evaluate(const data::Flight& flight, std::span<const int> frames) = 0;
};

struct RunPrecision {
  // "fp32", or the plugged-in target's name: runs are keyed by it (an int8 row is never
  // reused as an fp32 one) and written to OUT/<experiment>-<name>/ (fp32: OUT/<experiment>/).
  std::string name = "fp32";
  // Makes a run's model from the start model. `calibration_frames` of `flight` are what
  // the drone has before this run's fine-tune (its fine-tune set; a baseline, every frame
  // of its fold's segment). Empty: the float path.
  std::function<std::unique_ptr<RunModel>(const nn::Model& start, const data::Flight& flight,
                                          std::span<const int> calibration_frames, int threads)>
      make;
};

// The paper's protocol (Sec. "Experiment setup").
struct Protocol {
  double segment_s = 128.0;            // fine-tune segment per fold
  int gap_frames = 100;                // discarded on each side of it
  int folds = 3;
  double max_finetune_fraction = 0.75;
};

struct RunnerOptions {
  std::string data_dir;                // holds <flights>_subject<N>.lcmlog
  std::string flights = "field";       // the preset's "field" or "sim2real" flights
  std::string out_dir;                 // OUT; the experiment writes OUT/<experiment>/
  std::string model_path;              // the sim-pretrained start model
  std::string real_world_model_path;   // table1's real-world Frontnet ("" = none)
  std::vector<int> subjects = {1, 2, 3};
  Protocol protocol;                   // (the epochs are part of each grid point)
  int batch_size = 32;
  // Base seeds: each one repeats the grid over subjects x folds with its own folds,
  // shuffles, augmentation and dropout (a seed sweep); the summaries pool them.
  std::vector<uint64_t> seeds = {0};
  int threads = 2;
  bool training_progress = false;      // the trainer's own per-batch line
  std::ostream* log = nullptr;         // progress; nullptr = std::cerr
  Ranks* ranks = nullptr;              // MPI ranks; nullptr = this process runs everything
  RunPrecision precision;              // float unless a higher module plugs one in
};

struct RunnerReport {
  int planned = 0;   // runs in the grid x seeds x subjects x folds
  int reused = 0;    // already in results.csv
  int executed = 0;  // run now, on any rank (including those skipped as impossible)
  int skipped = 0;   // impossible for this flight (reason in the CSV and the log)
  int executed_here = 0;  // of `executed`, run by this rank
  std::string results_csv;
};

// The flight of a subject: DATA/<flights>_subject<N>.lcmlog (`simulate --preset paper`
// writes "field" and "sim2real" ones).
std::string SubjectFlightPath(const std::string& data_dir, int subject, const std::string& flights = "field");

// Checks what the runner needs before any work: the data folder, every subject's
// flight, the model files, the numbers. Throws std::invalid_argument naming the
// missing file or the bad value.
void CheckInputs(const RunnerOptions& options);

RunnerReport RunExperiment(const Experiment& experiment, const RunnerOptions& options);

// "1h02m", "3m05s", "12.3s".
std::string FormatDuration(double seconds);

}  // namespace nanotune::experiments
