#pragma once
// The paper's experiments on the simulated benchmark, as data: each is a grid of
// fine-tuning settings (plus the no-fine-tuning baseline) that the runner
// (core/experiments/runner.h) repeats over subjects x folds.
//
//   table1    Table I (sim rows) and Fig. r2_matrix: no fine-tuning vs ideal `all`
//             fine-tuning, evaluated on the same subject and on the other subjects
//   set-size  Fig. "fine-tuning set acquisition": MAE vs set size per acquisition rate
//   methods   Fig. "methods": MAE vs set size per fine-tuning method
//   losses    Fig. "losses": MAE vs state-consistency dt per label setup
//   table2    Table II's MAE columns: 4 methods x {512, 128} x {ideal, SSL}
//   sweep     a hyper-parameter sweep: the product of the given methods, label setups,
//             set sizes, rates, learning rates, epochs, lambda_sc and dt values
//
// Every run samples its fine-tune set from the start of the fold's 128 s segment
// (Protocol::segment_s) at the run's rate until its size is reached, so the test
// frames of a fold are the same for every setting (core/data/acquisition.h).

#include <string>
#include <string_view>
#include <vector>

#include "core/data/label_setup.h"
#include "core/nn/finetune_mode.h"

namespace nanotune::experiments {

enum class ExperimentKind { kTable1, kSetSize, kMethods, kLosses, kTable2, kSweep };

std::string_view ToString(ExperimentKind kind);
// Throws std::invalid_argument naming the bad value and listing the valid names.
ExperimentKind ParseExperiment(std::string_view name);
const std::vector<ExperimentKind>& AllExperiments();

// Which network a run starts from.
enum class StartModel {
  kSimulation,  // the sim-pretrained model (--model)
  kRealWorld,   // the shared real-world PULP-Frontnet (table1's reference row)
};

// One grid point: how a run fine-tunes (or not).
struct RunSettings {
  bool finetune = true;  // false: the start model as it is (the baseline)
  StartModel start = StartModel::kSimulation;
  nn::FineTuneMode method = nn::FineTuneMode::kAll;
  data::LabelSetup labels = data::LabelSetup::kIdeal;
  int size = 512;        // frames acquired from the segment
  double rate_hz = 4.0;  // acquisition rate
  double dt_s = 2.0;     // state-consistency time delta (unused by `ideal`)
  int epochs = 5;        // fine-tuning epochs (0 for a baseline)
  double lr = 1e-3;      // Adam's learning rate (0 for a baseline)
  double lambda_sc = 1.0;  // weight of the state-consistency loss (0 without one)
  // The set size a figure or table shows: `size`, except table2's SSL 128 column,
  // where the 128 are the subject-still frames that t32+sc128's state consistency
  // uses out of a 512-frame acquisition.
  int set_size = 512;

  // Seconds of flight the acquisition spans (size / rate).
  double flight_seconds() const { return finetune ? size / rate_hz : 0.0; }
  // "bn ideal 128 @ 1 Hz", "t32+sc dt 2 s ...", "no fine-tuning (sim)"; the learning
  // rate, epochs and lambda_sc are named when they differ from `reference`.
  std::string Describe() const;
  std::string Describe(const RunSettings& reference) const;
};

RunSettings Baseline(StartModel start = StartModel::kSimulation);

struct SkippedSetting {
  RunSettings settings;
  std::string reason;
};

struct Experiment {
  ExperimentKind kind = ExperimentKind::kTable1;
  std::string title;
  std::vector<RunSettings> grid;   // the baseline(s) first
  bool cross_subject = false;      // evaluate every run on every subject (table1)
  std::vector<SkippedSetting> skipped;  // impossible combinations, with the reason
};

// The axes of the `sweep` experiment: every combination is a grid point. A label
// setup without state consistency takes only the first dt and lambda_sc (they do not
// change it).
struct SweepAxes {
  std::vector<nn::FineTuneMode> methods = {nn::FineTuneMode::kAll};
  std::vector<data::LabelSetup> labels = {data::LabelSetup::kIdeal};
  std::vector<int> sizes = {512};
  std::vector<double> rates_hz = {4.0};
  std::vector<double> lrs = {1e-3};
  std::vector<int> epochs = {5};
  std::vector<double> lambda_scs = {1.0};
  std::vector<double> dts_s = {2.0};
};

struct GridOptions {
  bool quick = false;            // fewer grid points for a smoke run
  double segment_s = 128.0;      // the fine-tune segment (to drop impossible sizes)
  bool real_world_model = false; // table1: add the real-world Frontnet's baseline
  int epochs = 5;                // fine-tuning epochs of every grid point (not sweep's)
  SweepAxes sweep = {};          // the sweep experiment's axes
};

Experiment MakeExperiment(ExperimentKind kind, const GridOptions& options = {});

}  // namespace nanotune::experiments
