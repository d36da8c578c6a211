#include "core/experiments/runner.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <map>
#include <set>
#include <stdexcept>

#include "core/data/acquisition.h"
#include "core/data/flight_log.h"
#include "core/data/metrics.h"
#include "core/experiments/results.h"
#include "core/experiments/summary.h"
#include "core/nn/network.h"
#include "core/nn/onnx_io.h"
#include "core/train/finetune.h"
#include "core/util/mix64.h"

namespace nanotune::experiments {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

// One seed per (base seed, subject, fold), the same for every grid point, so that
// settings are compared on the same shuffles and augmentations.
uint64_t Mix(uint64_t seed, uint64_t value) { return MixSeed(seed, value + 1); }

double Seconds(Clock::time_point since) { return std::chrono::duration<double>(Clock::now() - since).count(); }

struct SubjectData {
  data::Flight flight;
  data::AcquisitionOptions acquisition;  // the subject's protocol; rate and size set per run
  std::vector<data::FineTuneSplit> folds;
  std::vector<std::vector<int>> test_frames;  // per fold: the labelled test frames
};

struct PlannedRun {
  const RunSettings* settings = nullptr;
  RunContext context;
  std::set<int> test_subjects;
  std::string key;
};

std::string SubjectName(int subject) { return "subject" + std::to_string(subject); }

void FillMetrics(RunRow& row, const data::RegressionMetrics& metrics) {
  row.mae = metrics.mae;
  row.r2 = metrics.r2;
  row.mean_mae = metrics.mean_mae;
  row.mean_r2 = metrics.mean_r2;
}

void FillNan(RunRow& row) {
  const double nan = std::nan("");
  row.mae = {nan, nan, nan, nan};
  row.r2 = {nan, nan, nan, nan};
  row.mean_mae = row.mean_r2 = row.spread_ratio = nan;
}

}  // namespace

std::string FormatDuration(double seconds) {
  char buffer[32];
  if (!std::isfinite(seconds)) return "?";
  if (seconds < 60.0) {
    std::snprintf(buffer, sizeof(buffer), "%.1fs", seconds);
  } else if (seconds < 3600.0) {
    const int s = static_cast<int>(std::lround(seconds));
    std::snprintf(buffer, sizeof(buffer), "%dm%02ds", s / 60, s % 60);
  } else {
    const int m = static_cast<int>(std::lround(seconds / 60.0));
    std::snprintf(buffer, sizeof(buffer), "%dh%02dm", m / 60, m % 60);
  }
  return buffer;
}

std::string SubjectFlightPath(const std::string& data_dir, int subject) {
  return (fs::path(data_dir) / ("field_subject" + std::to_string(subject) + ".lcmlog")).string();
}

void CheckInputs(const RunnerOptions& options) {
  if (options.data_dir.empty() || !fs::is_directory(options.data_dir)) {
    throw std::invalid_argument("--data " + options.data_dir + " is not a folder (expected the output of "
                                "`nanotune simulate --preset paper --out DIR`)");
  }
  if (options.subjects.empty()) throw std::invalid_argument("no subjects given");
  std::set<int> seen;
  for (int subject : options.subjects) {
    if (subject < 1) throw std::invalid_argument("subject numbers start at 1, got " + std::to_string(subject));
    if (!seen.insert(subject).second) throw std::invalid_argument("subject " + std::to_string(subject) + " given twice");
    const std::string path = SubjectFlightPath(options.data_dir, subject);
    if (!fs::is_regular_file(path)) {
      throw std::invalid_argument("missing flight " + path + " (subject " + std::to_string(subject) + ")");
    }
  }
  if (!fs::is_regular_file(options.model_path)) throw std::invalid_argument("missing model " + options.model_path);
  if (!options.real_world_model_path.empty() && !fs::is_regular_file(options.real_world_model_path)) {
    throw std::invalid_argument("missing real-world model " + options.real_world_model_path);
  }
  if (options.protocol.folds < 1) throw std::invalid_argument("--folds must be >= 1, got " + std::to_string(options.protocol.folds));
  if (options.epochs < 1) throw std::invalid_argument("--epochs must be >= 1, got " + std::to_string(options.epochs));
  if (options.threads < 1) throw std::invalid_argument("--threads must be >= 1, got " + std::to_string(options.threads));
}

RunnerReport RunExperiment(const Experiment& experiment, const RunnerOptions& options) {
  std::ostream& log = options.log ? *options.log : std::cerr;
  CheckInputs(options);
  const std::string name(ToString(experiment.kind));
  bool needs_real_world = false;
  for (const RunSettings& s : experiment.grid) needs_real_world |= s.start == StartModel::kRealWorld;
  if (needs_real_world && options.real_world_model_path.empty()) {
    throw std::invalid_argument("experiment " + name + " has a real-world baseline but no real-world model was given");
  }

  const fs::path dir = fs::path(options.out_dir) / name;
  fs::create_directories(dir);
  RunnerReport report;
  report.results_csv = (dir / "results.csv").string();
  ResultStore store(report.results_csv);
  if (store.dropped_lines() > 0) {
    log << name << ": dropped " << store.dropped_lines() << " incomplete line(s) of " << report.results_csv
        << " (an interrupted write); those runs are repeated\n";
  }
  for (const SkippedSetting& skip : experiment.skipped) {
    log << name << ": skipping " << skip.settings.Describe() << ": " << skip.reason << "\n";
  }

  // ---- Data, folds and models, before any training.
  std::map<int, SubjectData> subjects;
  for (int subject : options.subjects) {
    const std::string path = SubjectFlightPath(options.data_dir, subject);
    data::FlightLogReadResult read = data::ReadFlightLog(path);
    if (!read.issues.empty()) {
      log << name << ": " << path << ": " << read.issues.size() << " event(s) skipped while reading, first: "
          << read.issues.front().message << "\n";
    }
    SubjectData& d = subjects[subject];
    d.flight = std::move(read.flight);
    d.acquisition.duration_s = options.protocol.segment_s;
    d.acquisition.gap_frames = options.protocol.gap_frames;
    d.acquisition.folds = options.protocol.folds;
    d.acquisition.max_finetune_fraction = options.protocol.max_finetune_fraction;
    d.acquisition.seed = Mix(options.seed, static_cast<uint64_t>(subject));
    d.acquisition.rate_hz = data::FlightFrameRate(d.flight);
    d.acquisition.size = 1;
    d.folds = data::AcquireFineTuneFolds(d.flight, d.acquisition);
    const std::vector<int> labelled = train::LabelledFrames(d.flight);
    const std::set<int> has_label(labelled.begin(), labelled.end());
    for (const data::FineTuneSplit& split : d.folds) {
      std::vector<int> test;
      for (int frame : split.test) {
        if (has_label.count(frame)) test.push_back(frame);
      }
      if (test.size() < 2) {
        throw std::invalid_argument(path + ": fold " + std::to_string(split.fold) + " has " +
                                    std::to_string(test.size()) + " labelled test frames; at least 2 are needed");
      }
      d.test_frames.push_back(std::move(test));
    }
  }
  const nn::Model sim_model = nn::ImportOnnx(options.model_path);
  const nn::Model real_model = needs_real_world ? nn::ImportOnnx(options.real_world_model_path) : nn::Model{};
  const std::string sim_name = fs::path(options.model_path).filename().string();
  const std::string real_name = fs::path(options.real_world_model_path).filename().string();

  // ---- The plan: fold-major, so that an interrupted experiment has whole folds.
  std::vector<PlannedRun> plan;
  for (int fold = 0; fold < options.protocol.folds; ++fold) {
    for (int subject : options.subjects) {
      for (const RunSettings& settings : experiment.grid) {
        PlannedRun run;
        run.settings = &settings;
        run.context.experiment = name;
        run.context.model = settings.start == StartModel::kRealWorld ? real_name : sim_name;
        run.context.segment_s = options.protocol.segment_s;
        run.context.gap_frames = options.protocol.gap_frames;
        run.context.epochs = options.epochs;
        run.context.seed = options.seed;
        run.context.fold = fold;
        run.context.subject = subject;
        // A baseline is the same model for every subject: evaluated on its own subject only.
        if (experiment.cross_subject && settings.finetune) {
          run.test_subjects.insert(options.subjects.begin(), options.subjects.end());
        } else {
          run.test_subjects = {subject};
        }
        run.key = RunKey(settings, run.context);
        plan.push_back(std::move(run));
      }
    }
  }
  report.planned = static_cast<int>(plan.size());
  std::vector<const PlannedRun*> pending;
  for (const PlannedRun& run : plan) {
    if (store.Complete(run.key, run.test_subjects)) {
      ++report.reused;
    } else {
      pending.push_back(&run);
    }
  }
  log << name << ": " << plan.size() << " runs (" << experiment.grid.size() << " settings x "
      << options.subjects.size() << " subjects x " << options.protocol.folds << " folds)";
  if (report.reused > 0) log << "; reusing " << report.reused << " already in " << report.results_csv;
  log << "\n";

  // ---- Execution, with an ETA from the mean time of the runs of each kind so far.
  const Clock::time_point start = Clock::now();
  double finetune_seconds = 0.0, baseline_seconds = 0.0;
  int finetunes_done = 0, baselines_done = 0, finetunes_left = 0, baselines_left = 0;
  for (const PlannedRun* run : pending) (run->settings->finetune ? finetunes_left : baselines_left)++;
  for (size_t k = 0; k < pending.size(); ++k) {
    const PlannedRun& run = *pending[k];
    const RunSettings& settings = *run.settings;
    const int subject = run.context.subject;
    const int fold = run.context.fold;
    const double per_finetune = finetunes_done > 0 ? finetune_seconds / finetunes_done : NAN;
    const double per_baseline = baselines_done > 0 ? baseline_seconds / baselines_done : 0.0;
    const double eta = finetunes_left == 0 ? baselines_left * per_baseline
                                           : finetunes_left * per_finetune + baselines_left * per_baseline;
    log << "[" << (report.reused + k + 1) << "/" << plan.size() << "] " << name << " " << SubjectName(subject)
        << " fold " << (fold + 1) << "/" << options.protocol.folds << ": " << settings.Describe() << " | elapsed "
        << FormatDuration(Seconds(start)) << " | ETA " << (k == 0 ? std::string("?") : FormatDuration(eta)) << "\n";
    log.flush();

    const Clock::time_point run_start = Clock::now();
    SubjectData& own = subjects.at(subject);
    nn::Network network(settings.start == StartModel::kRealWorld ? real_model : sim_model);
    network.set_threads(options.threads);
    RunRow base;
    base.settings = settings;
    base.context = run.context;
    base.segment_begin = own.folds[fold].segment_begin;
    std::string skip_reason;
    if (settings.finetune) {
      try {
        data::AcquisitionOptions acquisition = own.acquisition;
        acquisition.rate_hz = settings.rate_hz;
        acquisition.size = settings.size;
        const data::FineTuneSplit split = data::AcquireFineTuneSplit(own.flight, acquisition, base.segment_begin);
        train::FineTuneOptions fine_tune;
        fine_tune.method = settings.method;
        fine_tune.labels = settings.labels;
        fine_tune.dt_s = settings.dt_s;
        fine_tune.epochs = options.epochs;
        fine_tune.batch_size = options.batch_size;
        fine_tune.seed = Mix(Mix(options.seed, static_cast<uint64_t>(subject)), static_cast<uint64_t>(fold));
        fine_tune.threads = options.threads;
        fine_tune.progress = options.training_progress;
        fine_tune.label = name + " " + SubjectName(subject);
        train::FineTune(network, own.flight, split.finetune, fine_tune);
        base.finetune_frames = static_cast<int>(split.finetune.size());
      } catch (const std::invalid_argument& error) {
        skip_reason = error.what();
      }
    }
    std::vector<RunRow> rows;
    for (int test_subject : run.test_subjects) {
      RunRow row = base;
      row.test_subject = test_subject;
      const SubjectData& tested = subjects.at(test_subject);
      const std::vector<int>& frames = tested.test_frames[fold];
      row.test_frames = static_cast<int>(frames.size());
      if (!skip_reason.empty()) {
        row.status = "skipped";
        row.note = skip_reason;
        FillNan(row);
        rows.push_back(std::move(row));
        continue;
      }
      const train::Evaluation evaluation = train::EvaluateModel(network, tested.flight, frames);
      FillMetrics(row, evaluation.metrics);
      const data::DegenerationVerdict& verdict = evaluation.degeneration;
      row.degenerate = verdict.degenerate;
      row.spread_ratio = verdict.mean_spread_ratio;
      if (verdict.degenerate) row.note = verdict.message;
      rows.push_back(std::move(row));
    }
    const double seconds = Seconds(run_start);
    for (RunRow& row : rows) row.seconds = seconds;
    store.Append(rows);
    if (settings.finetune) {
      finetune_seconds += seconds;
      ++finetunes_done;
      --finetunes_left;
    } else {
      baseline_seconds += seconds;
      ++baselines_done;
      --baselines_left;
    }
    ++report.executed;
    if (!skip_reason.empty()) {
      ++report.skipped;
      log << "    skipped: " << skip_reason << "\n";
      continue;
    }
    for (const RunRow& row : rows) {
      char line[200];
      std::snprintf(line, sizeof(line), "    %s%s: MAE %.3f  R2 %.1f%%%s", experiment.cross_subject ? "on " : "",
                    experiment.cross_subject ? SubjectName(row.test_subject).c_str() : "test frames", row.mean_mae,
                    100.0 * row.mean_r2, row.degenerate ? "  DEGENERATE" : "");
      log << line << "\n";
    }
    log << "    (" << FormatDuration(seconds) << ")\n";
  }
  log << name << ": " << report.executed << " run(s) done in " << FormatDuration(Seconds(start)) << ", "
      << report.reused << " reused, " << report.skipped << " skipped as impossible\n";

  // ---- Summaries of this invocation's runs (rows of other settings in the file are left out).
  std::set<std::string> keys;
  for (const PlannedRun& run : plan) keys.insert(run.key);
  std::vector<RunRow> rows;
  for (const RunRow& row : store.rows()) {
    if (keys.count(RunKey(row.settings, row.context))) rows.push_back(row);
  }
  WriteSummaries(experiment, rows, dir.string(), log);
  return report;
}

}  // namespace nanotune::experiments
