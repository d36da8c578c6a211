#include "core/experiments/runner.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <iostream>
#include <map>
#include <numeric>
#include <optional>
#include <set>
#include <stdexcept>

#include "core/data/acquisition.h"
#include "core/data/flight_log.h"
#include "core/data/metrics.h"
#include "core/experiments/input_digest.h"
#include "core/experiments/results.h"
#include "core/experiments/summary.h"
#include "core/util/csv.h"
#include "core/nn/network.h"
#include "core/nn/onnx_io.h"
#include "core/train/finetune.h"
#include "core/util/mix64.h"

namespace nanotune::experiments {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

// The float (GAP9) path: the runner's default RunModel.
class FloatRunModel : public RunModel {
 public:
  FloatRunModel(const nn::Model& start, int threads) : network_(start) { network_.set_threads(threads); }
  void FineTune(const data::Flight& flight, std::span<const int> frames, const train::FineTuneOptions& options) override {
    train::FineTune(network_, flight, frames, options);
  }
  train::Evaluation Evaluate(const data::Flight& flight, std::span<const int> frames) override {
    return train::EvaluateModel(network_, flight, frames);
  }

 private:
  nn::Network network_;
};

std::unique_ptr<RunModel> MakeRunModel(const RunPrecision& precision, const nn::Model& start, const data::Flight& flight,
                                       std::span<const int> calibration_frames, int threads) {
  if (!precision.make) return std::make_unique<FloatRunModel>(start, threads);
  return precision.make(start, flight, calibration_frames, threads);
}

// OUT/<experiment>/ for the float path, OUT/<experiment>-<precision>/ otherwise.
std::string OutputName(const std::string& experiment, const RunPrecision& precision) {
  return precision.make ? experiment + "-" + precision.name : experiment;
}

// One seed per (base seed, subject, fold), the same for every grid point, so that
// settings are compared on the same shuffles and augmentations.
uint64_t Mix(uint64_t seed, uint64_t value) { return MixSeed(seed, value + 1); }

double Seconds(Clock::time_point since) { return std::chrono::duration<double>(Clock::now() - since).count(); }

// A subject's folds under one base seed.
struct SubjectFolds {
  const data::Flight* flight = nullptr;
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

// What every run reads, loaded once per process.
struct Inputs {
  std::map<int, data::Flight> flights;
  std::map<int, std::string> flight_digests;
  std::map<std::pair<uint64_t, int>, SubjectFolds> folds;  // by (seed, subject)
  nn::Model sim_model, real_model;
  std::string sim_name, real_name, sim_digest, real_digest;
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

std::string SubjectFlightPath(const std::string& data_dir, int subject, const std::string& flights) {
  return (fs::path(data_dir) / (flights + "_subject" + std::to_string(subject) + ".lcmlog")).string();
}

void CheckInputs(const RunnerOptions& options) {
  if (options.data_dir.empty() || !fs::is_directory(options.data_dir)) {
    throw std::invalid_argument("--data " + options.data_dir + " is not a folder (expected the output of "
                                "`nanotune simulate --preset paper --out DIR`)");
  }
  if (options.flights != "field" && options.flights != "sim2real") {
    throw std::invalid_argument("unknown flights '" + options.flights + "' (expected 'field' or 'sim2real')");
  }
  if (options.subjects.empty()) throw std::invalid_argument("no subjects given");
  std::set<int> seen;
  for (int subject : options.subjects) {
    if (subject < 1) throw std::invalid_argument("subject numbers start at 1, got " + std::to_string(subject));
    if (!seen.insert(subject).second) throw std::invalid_argument("subject " + std::to_string(subject) + " given twice");
    const std::string path = SubjectFlightPath(options.data_dir, subject, options.flights);
    if (!fs::is_regular_file(path)) {
      throw std::invalid_argument("missing flight " + path + " (subject " + std::to_string(subject) + ")");
    }
  }
  if (!fs::is_regular_file(options.model_path)) throw std::invalid_argument("missing model " + options.model_path);
  if (!options.real_world_model_path.empty() && !fs::is_regular_file(options.real_world_model_path)) {
    throw std::invalid_argument("missing real-world model " + options.real_world_model_path);
  }
  if (options.protocol.folds < 1) throw std::invalid_argument("--folds must be >= 1, got " + std::to_string(options.protocol.folds));
  if (options.threads < 1) throw std::invalid_argument("--threads must be >= 1, got " + std::to_string(options.threads));
  if (options.seeds.empty()) throw std::invalid_argument("no seeds given (--seeds needs at least one)");
  std::set<uint64_t> seeds;
  for (uint64_t seed : options.seeds) {
    if (!seeds.insert(seed).second) throw std::invalid_argument("seed " + std::to_string(seed) + " given twice");
  }
}

namespace {

void LoadInputs(const Experiment& experiment, const RunnerOptions& options, bool needs_real_world, bool root,
                std::ostream& log, Inputs& in) {
  const std::string name(ToString(experiment.kind));
  for (int subject : options.subjects) {
    const std::string path = SubjectFlightPath(options.data_dir, subject, options.flights);
    data::FlightLogReadResult read = data::ReadFlightLog(path);
    if (root && !read.issues.empty()) {
      log << name << ": " << path << ": " << read.issues.size() << " event(s) skipped while reading, first: "
          << read.issues.front().message << "\n";
    }
    in.flights[subject] = std::move(read.flight);
    in.flight_digests[subject] = FileSha256(path);
  }
  for (uint64_t seed : options.seeds) {
    for (int subject : options.subjects) {
      SubjectFolds& d = in.folds[{seed, subject}];
      d.flight = &in.flights.at(subject);
      d.acquisition.duration_s = options.protocol.segment_s;
      d.acquisition.gap_frames = options.protocol.gap_frames;
      d.acquisition.folds = options.protocol.folds;
      d.acquisition.max_finetune_fraction = options.protocol.max_finetune_fraction;
      d.acquisition.seed = Mix(seed, static_cast<uint64_t>(subject));
      d.acquisition.rate_hz = data::FlightFrameRate(*d.flight);
      d.acquisition.size = 1;
      d.folds = data::AcquireFineTuneFolds(*d.flight, d.acquisition);
      const std::vector<int> labelled = train::LabelledFrames(*d.flight);
      const std::set<int> has_label(labelled.begin(), labelled.end());
      for (const data::FineTuneSplit& split : d.folds) {
        std::vector<int> test;
        for (int frame : split.test) {
          if (has_label.count(frame)) test.push_back(frame);
        }
        if (test.size() < 2) {
          throw std::invalid_argument(SubjectFlightPath(options.data_dir, subject, options.flights) + ": fold " +
                                      std::to_string(split.fold) + " has " + std::to_string(test.size()) +
                                      " labelled test frames; at least 2 are needed");
        }
        d.test_frames.push_back(std::move(test));
      }
    }
  }
  in.sim_model = nn::ImportOnnx(options.model_path);
  in.sim_name = fs::path(options.model_path).filename().string();
  in.sim_digest = FileSha256(options.model_path);
  if (needs_real_world) {
    in.real_model = nn::ImportOnnx(options.real_world_model_path);
    in.real_name = fs::path(options.real_world_model_path).filename().string();
    in.real_digest = FileSha256(options.real_world_model_path);
  }
}

// The plan: seed-major, then fold-major, so that an interrupted experiment has whole folds.
std::vector<PlannedRun> MakePlan(const Experiment& experiment, const RunnerOptions& options, const Inputs& in) {
  const std::string name(ToString(experiment.kind));
  std::vector<PlannedRun> plan;
  for (uint64_t seed : options.seeds) {
    for (int fold = 0; fold < options.protocol.folds; ++fold) {
      for (int subject : options.subjects) {
        for (const RunSettings& settings : experiment.grid) {
          PlannedRun run;
          run.settings = &settings;
          const bool real = settings.start == StartModel::kRealWorld;
          run.context.experiment = name;
          run.context.model = real ? in.real_name : in.sim_name;
          run.context.segment_s = options.protocol.segment_s;
          run.context.gap_frames = options.protocol.gap_frames;
          run.context.seed = seed;
          run.context.fold = fold;
          run.context.subject = subject;
          // A baseline is the same model for every subject: evaluated on its own subject only.
          if (experiment.cross_subject && settings.finetune) {
            run.test_subjects.insert(options.subjects.begin(), options.subjects.end());
          } else {
            run.test_subjects = {subject};
          }
          // What the run reads besides its settings: the model's and the flights' bytes,
          // and the options that move folds or change training without a column.
          std::vector<std::string> parts = {"model=" + (real ? in.real_digest : in.sim_digest),
                                            "folds=" + std::to_string(options.protocol.folds),
                                            "max_finetune_fraction=" + FormatValue(options.protocol.max_finetune_fraction),
                                            "batch_size=" + std::to_string(options.batch_size),
                                            "flight" + std::to_string(subject) + "=" + in.flight_digests.at(subject)};
          // (fp32 adds nothing, so results.csv files from before there was a choice resume.)
          if (options.precision.make) parts.push_back("precision=" + options.precision.name);
          for (int tested : run.test_subjects) {
            if (tested != subject) parts.push_back("flight" + std::to_string(tested) + "=" + in.flight_digests.at(tested));
          }
          run.context.inputs = InputDigest(parts);
          run.key = RunKey(settings, run.context);
          plan.push_back(std::move(run));
        }
      }
    }
  }
  return plan;
}

// What a run costs, roughly (training a frame ~ 3 inferences; every test frame is one).
double ExpectedCost(const PlannedRun& run, const Inputs& in) {
  double cost = run.settings->finetune ? 3.0 * run.settings->size * run.settings->epochs : 0.0;
  for (int tested : run.test_subjects) {
    cost += static_cast<double>(in.folds.at({run.context.seed, tested}).test_frames[run.context.fold].size());
  }
  return cost;
}

// Fine-tunes and evaluates one run: its rows, one per test subject ("skipped" rows,
// with the reason, when the flight cannot support the setting).
std::vector<RunRow> ExecuteRun(const PlannedRun& run, const Inputs& in, const RunnerOptions& options,
                               const std::string& name) {
  const RunSettings& settings = *run.settings;
  const int subject = run.context.subject;
  const int fold = run.context.fold;
  const uint64_t seed = run.context.seed;
  const Clock::time_point run_start = Clock::now();
  const SubjectFolds& own = in.folds.at({seed, subject});
  const nn::Model& start = settings.start == StartModel::kRealWorld ? in.real_model : in.sim_model;
  std::unique_ptr<RunModel> model;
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
      const data::FineTuneSplit split = data::AcquireFineTuneSplit(*own.flight, acquisition, base.segment_begin);
      train::FineTuneOptions fine_tune;
      fine_tune.method = settings.method;
      fine_tune.labels = settings.labels;
      fine_tune.dt_s = settings.dt_s;
      fine_tune.lambda_sc = settings.lambda_sc;
      fine_tune.lr = settings.lr;
      fine_tune.epochs = settings.epochs;
      fine_tune.batch_size = options.batch_size;
      fine_tune.seed = Mix(Mix(seed, static_cast<uint64_t>(subject)), static_cast<uint64_t>(fold));
      fine_tune.threads = options.threads;
      fine_tune.progress = options.training_progress;
      fine_tune.label = name + " " + SubjectName(subject);
      model = MakeRunModel(options.precision, start, *own.flight, split.finetune, options.threads);
      model->FineTune(*own.flight, split.finetune, fine_tune);
      base.finetune_frames = static_cast<int>(split.finetune.size());
    } catch (const std::invalid_argument& error) {
      skip_reason = error.what();
    }
  } else {
    // A baseline has no fine-tune set: the drone has its fold's whole segment.
    std::vector<int> segment(base.segment_begin < own.folds[fold].segment_end
                                 ? own.folds[fold].segment_end - base.segment_begin : 0);
    std::iota(segment.begin(), segment.end(), base.segment_begin);
    model = MakeRunModel(options.precision, start, *own.flight, segment, options.threads);
  }
  std::vector<RunRow> rows;
  for (int test_subject : run.test_subjects) {
    RunRow row = base;
    row.test_subject = test_subject;
    const SubjectFolds& tested = in.folds.at({seed, test_subject});
    const std::vector<int>& frames = tested.test_frames[fold];
    row.test_frames = static_cast<int>(frames.size());
    if (!skip_reason.empty()) {
      row.status = "skipped";
      row.note = skip_reason;
      FillNan(row);
      rows.push_back(std::move(row));
      continue;
    }
    const train::Evaluation evaluation = model->Evaluate(*tested.flight, frames);
    FillMetrics(row, evaluation.metrics);
    const data::DegenerationVerdict& verdict = evaluation.degeneration;
    row.degenerate = verdict.degenerate;
    row.spread_ratio = verdict.mean_spread_ratio;
    if (verdict.degenerate) row.note = verdict.message;
    rows.push_back(std::move(row));
  }
  const double seconds = Seconds(run_start);
  for (RunRow& row : rows) row.seconds = seconds;
  return rows;
}

void LogRunResult(const std::vector<RunRow>& rows, bool cross_subject, const std::string& prefix, std::ostream& log) {
  if (rows.empty()) return;
  if (!rows.front().ok()) {
    log << prefix << "    skipped: " << rows.front().note << "\n";
    return;
  }
  for (const RunRow& row : rows) {
    char line[200];
    std::snprintf(line, sizeof(line), "    %s%s: MAE %.3f  R2 %.1f%%%s", cross_subject ? "on " : "",
                  cross_subject ? SubjectName(row.test_subject).c_str() : "test frames", row.mean_mae,
                  100.0 * row.mean_r2, row.degenerate ? "  DEGENERATE" : "");
    log << prefix << line << "\n";
  }
  log << prefix << "    (" << FormatDuration(rows.front().seconds) << ")\n";
}

// Rows as CSV text (for the trip to rank 0) and back.
std::string RowsToText(const std::vector<RunRow>& rows) {
  std::string text;
  for (const RunRow& row : rows) text += CsvLine(ToCsv(row));
  return text;
}

std::vector<RunRow> RowsFromText(const std::string& text) {
  const CsvTable table = ParseCsv(CsvLine(ResultColumns()) + text);
  if (table.dropped_lines > 0) throw std::runtime_error("a result from another rank did not parse as results.csv rows");
  std::vector<RunRow> rows;
  for (const CsvRow& fields : table.rows) rows.push_back(FromCsv(table, fields));
  return rows;
}

}  // namespace

RunnerReport RunExperiment(const Experiment& experiment, const RunnerOptions& options) {
  std::ostream& log = options.log ? *options.log : std::cerr;
  Ranks* ranks = options.ranks != nullptr && options.ranks->size() > 1 ? options.ranks : nullptr;
  const int rank = ranks ? ranks->rank() : 0;
  const int world = ranks ? ranks->size() : 1;
  const bool root = rank == 0;
  const std::string prefix = ranks ? "[rank " + std::to_string(rank) + "/" + std::to_string(world) + "] " : "";
  CheckInputs(options);
  const std::string name(ToString(experiment.kind));
  bool needs_real_world = false;
  for (const RunSettings& s : experiment.grid) needs_real_world |= s.start == StartModel::kRealWorld;
  if (needs_real_world && options.real_world_model_path.empty()) {
    throw std::invalid_argument("experiment " + name + " has a real-world baseline but no real-world model was given");
  }

  // ---- Data, folds and models, before any training (every rank reads them).
  Inputs in;
  LoadInputs(experiment, options, needs_real_world, root, log, in);
  const std::vector<PlannedRun> plan = MakePlan(experiment, options, in);

  const fs::path dir = fs::path(options.out_dir) / OutputName(name, options.precision);
  RunnerReport report;
  report.results_csv = (dir / "results.csv").string();
  report.planned = static_cast<int>(plan.size());

  // ---- Rank 0 finds the pending runs (results.csv is its alone) and tells the others.
  std::optional<ResultStore> store;
  std::vector<int64_t> pending;
  if (root) {
    try {
      fs::create_directories(dir);
      store.emplace(report.results_csv);
    } catch (...) {
      if (ranks) {
        std::vector<int64_t> failed = {-1};
        ranks->Broadcast(failed);
      }
      throw;
    }
    if (store->dropped_lines() > 0) {
      log << name << ": dropped " << store->dropped_lines() << " incomplete line(s) of " << report.results_csv
          << " (an interrupted write); those runs are repeated\n";
    }
    for (const SkippedSetting& skip : experiment.skipped) {
      log << name << ": skipping " << skip.settings.Describe() << ": " << skip.reason << "\n";
    }
    for (size_t k = 0; k < plan.size(); ++k) {
      if (!store->Complete(plan[k].key, plan[k].test_subjects)) pending.push_back(static_cast<int64_t>(k));
    }
  }
  if (ranks) {
    ranks->Broadcast(pending);
    if (!pending.empty() && pending.front() < 0) {
      throw std::runtime_error("rank 0 could not open " + report.results_csv + " (its message says why)");
    }
  }
  report.reused = report.planned - static_cast<int>(pending.size());
  if (root) {
    log << name << ": " << plan.size() << " runs (" << experiment.grid.size() << " settings x "
        << options.seeds.size() << " seed(s) x " << options.subjects.size() << " subjects x " << options.protocol.folds
        << " folds)";
    if (report.reused > 0) log << "; reusing " << report.reused << " already in " << report.results_csv;
    if (ranks) log << "; " << pending.size() << " to run on " << world << " ranks";
    log << "\n";
  }

  // ---- This rank's share (all of it without ranks), in plan order.
  std::vector<double> costs;
  for (int64_t k : pending) costs.push_back(ExpectedCost(plan[static_cast<size_t>(k)], in));
  const std::vector<int> owner = AssignRuns(costs, world);
  std::vector<size_t> mine;  // positions in `pending`
  for (size_t p = 0; p < pending.size(); ++p) {
    if (owner[p] == rank) mine.push_back(p);
  }

  // Rank 0 takes in what the others finished whenever it is between runs.
  size_t received = 0;
  const size_t remote = pending.size() - (root ? mine.size() : 0);
  auto take_results = [&](bool wait) {
    while (received < remote) {
      std::optional<std::pair<int64_t, std::string>> result = ranks->ReceiveResult(wait);
      if (!result) return;
      const std::vector<RunRow> rows = RowsFromText(result->second);
      store->Append(rows);
      ++received;
      ++report.executed;
      if (!rows.empty() && !rows.front().ok()) ++report.skipped;
    }
  };

  // ---- Execution, with an ETA from the mean time of the runs of each kind so far.
  const Clock::time_point start = Clock::now();
  double finetune_seconds = 0.0, baseline_seconds = 0.0;
  int finetunes_done = 0, baselines_done = 0, finetunes_left = 0, baselines_left = 0;
  for (size_t p : mine) (plan[static_cast<size_t>(pending[p])].settings->finetune ? finetunes_left : baselines_left)++;
  try {
    for (size_t m = 0; m < mine.size(); ++m) {
      const size_t p = mine[m];
      const PlannedRun& run = plan[static_cast<size_t>(pending[p])];
      const RunSettings& settings = *run.settings;
      const double per_finetune = finetunes_done > 0 ? finetune_seconds / finetunes_done : NAN;
      const double per_baseline = baselines_done > 0 ? baseline_seconds / baselines_done : 0.0;
      const double eta = finetunes_left == 0 ? baselines_left * per_baseline
                                             : finetunes_left * per_finetune + baselines_left * per_baseline;
      log << prefix << "[" << (report.reused + p + 1) << "/" << plan.size() << "] " << name << " ";
      if (options.seeds.size() > 1) log << "seed " << run.context.seed << " ";
      log << SubjectName(run.context.subject) << " fold " << (run.context.fold + 1) << "/" << options.protocol.folds
          << ": " << settings.Describe() << " | elapsed " << FormatDuration(Seconds(start)) << " | ETA "
          << (m == 0 ? std::string("?") : FormatDuration(eta)) << "\n";
      log.flush();

      const std::vector<RunRow> rows = ExecuteRun(run, in, options, name);
      if (root) {
        store->Append(rows);
      } else {
        ranks->SendToRoot(pending[p], RowsToText(rows));
      }
      const double seconds = rows.empty() ? 0.0 : rows.front().seconds;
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
      ++report.executed_here;
      if (!rows.empty() && !rows.front().ok()) ++report.skipped;
      LogRunResult(rows, experiment.cross_subject, prefix, log);
      if (root && ranks) take_results(false);
    }
    if (root && ranks) take_results(true);
  } catch (const std::exception& error) {
    if (!ranks) throw;
    // The others would wait for this rank forever: end them all.
    log << prefix << name << " failed: " << error.what() << "\n";
    log.flush();
    ranks->Abort(1);
  }
  if (ranks) ranks->Finish();
  if (!root) {
    log << prefix << name << ": " << report.executed_here << " run(s) done in " << FormatDuration(Seconds(start))
        << "\n";
    return report;
  }
  log << name << ": " << report.executed << " run(s) done in " << FormatDuration(Seconds(start)) << ", "
      << report.reused << " reused, " << report.skipped << " skipped as impossible\n";

  // ---- The file in plan order whoever ran what, then the summaries of this
  // invocation's runs (rows of other settings in the file are left out).
  std::vector<std::string> order;
  for (const PlannedRun& run : plan) order.push_back(run.key);
  if (report.executed > 0 || store->dropped_lines() > 0) store->Canonicalize(order);
  const std::set<std::string> keys(order.begin(), order.end());
  std::vector<RunRow> rows;
  for (const RunRow& row : store->rows()) {
    if (keys.count(RunKey(row.settings, row.context))) rows.push_back(row);
  }
  WriteSummaries(experiment, rows, dir.string(), log);
  return report;
}

}  // namespace nanotune::experiments
