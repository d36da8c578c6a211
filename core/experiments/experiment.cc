#include "core/experiments/experiment.h"

#include <cmath>
#include <stdexcept>

#include "core/report/markdown.h"
#include "core/train/learning_rate.h"

#include <cstdio>

namespace nanotune::experiments {
namespace {

constexpr ExperimentKind kKinds[] = {ExperimentKind::kTable1, ExperimentKind::kSetSize, ExperimentKind::kMethods,
                                     ExperimentKind::kLosses, ExperimentKind::kTable2, ExperimentKind::kSweep};

RunSettings FineTuneSetting(nn::FineTuneMode method, data::LabelSetup labels, int size, double rate_hz,
                            double dt_s = 2.0, int epochs = 5) {
  RunSettings s;
  s.epochs = epochs;
  s.method = method;
  s.labels = labels;
  s.size = size;
  s.rate_hz = rate_hz;
  s.dt_s = dt_s;
  s.set_size = size;
  return s;
}

// Adds `s` to the grid, or to the skipped list when the segment cannot hold it.
void AddIfPossible(Experiment& experiment, const RunSettings& s, double segment_s) {
  const int most = static_cast<int>(std::floor(s.rate_hz * segment_s + 1e-9));
  if (s.size > most) {
    experiment.skipped.push_back(
        {s, std::to_string(s.size) + " frames at " + report::FormatShort(s.rate_hz) + " Hz need " + report::FormatShort(s.size / s.rate_hz) +
                " s of flight, more than the " + report::FormatShort(segment_s) + " s segment (at most " + std::to_string(most) +
                " frames)"});
    return;
  }
  experiment.grid.push_back(s);
}

template <typename T>
void CheckAxis(const std::vector<T>& values, const char* flag, const char* allowed, bool (*valid)(T)) {
  if (values.empty()) throw std::invalid_argument(std::string(flag) + " is empty (give at least one value)");
  for (T value : values) {
    if (!valid(value)) {
      throw std::invalid_argument(std::string(flag) + " " + report::FormatShort(static_cast<double>(value)) +
                                  ": must be " + allowed);
    }
  }
}

void CheckSweep(const SweepAxes& axes) {
  if (axes.methods.empty()) throw std::invalid_argument("--methods is empty (give at least one method)");
  if (axes.labels.empty()) throw std::invalid_argument("--labels is empty (give at least one label setup)");
  CheckAxis<int>(axes.sizes, "--sizes", "an integer from 1 to 100000", [](int v) { return v >= 1 && v <= 100000; });
  CheckAxis<double>(axes.rates_hz, "--rates", "a rate from 0.001 to 1000 Hz",
                    [](double v) { return v >= 1e-3 && v <= 1e3; });
  CheckAxis<double>(axes.lrs, "--lr", train::kLearningRateRule, train::IsValidLearningRate);
  CheckAxis<int>(axes.epochs, "--epochs", "an integer from 1 to 10000", [](int v) { return v >= 1 && v <= 10000; });
  CheckAxis<double>(axes.lambda_scs, "--lambda-sc", "a weight from 0 to 1e6",
                    [](double v) { return v >= 0.0 && v <= 1e6; });
  CheckAxis<double>(axes.dts_s, "--dt", "a time delta from 0.01 to 100 s", [](double v) { return v >= 0.01 && v <= 100.0; });
}

void AddSweep(Experiment& e, const SweepAxes& axes, double segment) {
  CheckSweep(axes);
  for (nn::FineTuneMode method : axes.methods) {
    for (data::LabelSetup labels : axes.labels) {
      const bool sc = data::Spec(labels).state_consistency;
      const std::vector<double> dts = sc ? axes.dts_s : std::vector<double>{axes.dts_s.front()};
      const std::vector<double> lambdas = sc ? axes.lambda_scs : std::vector<double>{axes.lambda_scs.front()};
      for (int size : axes.sizes) {
        for (double rate : axes.rates_hz) {
          for (double lr : axes.lrs) {
            for (int epochs : axes.epochs) {
              for (double lambda_sc : lambdas) {
                for (double dt : dts) {
                  RunSettings s = FineTuneSetting(method, labels, size, rate, dt, epochs);
                  s.lr = lr;
                  s.lambda_sc = lambda_sc;
                  AddIfPossible(e, s, segment);
                }
              }
            }
          }
        }
      }
    }
  }
}

// "0.001", "3e-05": a learning rate as a user types it.
std::string FormatG(double value) {
  char buffer[32];
  std::snprintf(buffer, sizeof(buffer), "%g", value);
  return buffer;
}

}  // namespace

std::string_view ToString(ExperimentKind kind) {
  switch (kind) {
    case ExperimentKind::kTable1: return "table1";
    case ExperimentKind::kSetSize: return "set-size";
    case ExperimentKind::kMethods: return "methods";
    case ExperimentKind::kLosses: return "losses";
    case ExperimentKind::kTable2: return "table2";
    case ExperimentKind::kSweep: return "sweep";
  }
  return "?";
}

const std::vector<ExperimentKind>& AllExperiments() {
  static const std::vector<ExperimentKind> kinds(std::begin(kKinds), std::end(kKinds));
  return kinds;
}

ExperimentKind ParseExperiment(std::string_view name) {
  std::string valid;
  for (ExperimentKind kind : kKinds) {
    if (ToString(kind) == name) return kind;
    valid += (valid.empty() ? "" : ", ") + std::string(ToString(kind));
  }
  throw std::invalid_argument("unknown experiment '" + std::string(name) + "'; valid: " + valid);
}

std::string RunSettings::Describe() const { return Describe(RunSettings{}); }

std::string RunSettings::Describe(const RunSettings& reference) const {
  if (!finetune) {
    return std::string("no fine-tuning (") + (start == StartModel::kRealWorld ? "real-world" : "sim") + " model)";
  }
  std::string text = std::string(nn::ToString(method)) + " " + data::ToString(labels) + " " +
                     std::to_string(size) + " @ " + report::FormatShort(rate_hz) + " Hz (" + report::FormatShort(flight_seconds()) + " s)";
  if (data::Spec(labels).state_consistency) text += " dt " + report::FormatShort(dt_s) + " s";
  if (data::Spec(labels).state_consistency && lambda_sc != reference.lambda_sc) {
    text += " lambda_sc " + report::FormatShort(lambda_sc);
  }
  if (lr != reference.lr) text += " lr " + FormatG(lr);
  if (epochs != reference.epochs) text += " " + std::to_string(epochs) + " epochs";
  if (set_size != size) text += " [set size " + std::to_string(set_size) + "]";
  return text;
}

RunSettings Baseline(StartModel start) {
  RunSettings s;
  s.finetune = false;
  s.start = start;
  s.size = 0;
  s.rate_hz = 0.0;
  s.dt_s = 0.0;
  s.epochs = 0;
  s.lr = 0.0;
  s.lambda_sc = 0.0;
  s.set_size = 0;
  return s;
}

Experiment MakeExperiment(ExperimentKind kind, const GridOptions& options) {
  using nn::FineTuneMode;
  using data::LabelSetup;
  Experiment e;
  e.kind = kind;
  e.grid.push_back(Baseline());
  const bool quick = options.quick;
  const double segment = options.segment_s;
  const int epochs = options.epochs;
  if (epochs < 1 || epochs > 10000) {
    throw std::invalid_argument("--epochs " + std::to_string(epochs) + ": must be an integer from 1 to 10000");
  }
  switch (kind) {
    case ExperimentKind::kTable1: {
      e.title = "Table I (sim): no fine-tuning vs ideal fine-tuning, same subject vs other subjects";
      e.cross_subject = true;
      if (options.real_world_model) e.grid.push_back(Baseline(StartModel::kRealWorld));
      AddIfPossible(e, FineTuneSetting(FineTuneMode::kAll, LabelSetup::kIdeal, 512, 4.0, 2.0, epochs), segment);
      break;
    }
    case ExperimentKind::kSetSize: {
      e.title = "Fine-tuning set acquisition: MAE vs set size per acquisition rate (all, ideal)";
      const std::vector<double> rates = quick ? std::vector<double>{1.0, 4.0} : std::vector<double>{0.5, 1.0, 2.0, 4.0};
      const std::vector<int> sizes = quick ? std::vector<int>{32, 128, 512} : std::vector<int>{16, 32, 64, 128, 256, 512};
      for (double rate : rates) {
        for (int size : sizes) AddIfPossible(e, FineTuneSetting(FineTuneMode::kAll, LabelSetup::kIdeal, size, rate, 2.0, epochs), segment);
      }
      break;
    }
    case ExperimentKind::kMethods: {
      e.title = "Fine-tuning methods: MAE vs set size (ideal labels, the whole segment)";
      const std::vector<int> sizes = quick ? std::vector<int>{128, 512} : std::vector<int>{32, 64, 128, 256, 512};
      for (FineTuneMode method : nn::AllFineTuneModes()) {
        // The set spans the whole segment: the paper's finding that a longer flight at a
        // lower rate beats a shorter one at a higher rate.
        for (int size : sizes) AddIfPossible(e, FineTuneSetting(method, LabelSetup::kIdeal, size, size / segment, 2.0, epochs), segment);
      }
      break;
    }
    case ExperimentKind::kLosses: {
      e.title = "Self-supervised losses: MAE vs state-consistency dt per label setup (all, 512 @ 4 Hz)";
      const std::vector<double> dts = quick ? std::vector<double>{1.0, 2.0} : std::vector<double>{0.5, 1.0, 2.0, 4.0};
      for (const data::LabelSetupSpec& spec : data::AllLabelSetups()) {
        if (!spec.state_consistency) {  // dt does not matter: one run, drawn across the dt axis
          AddIfPossible(e, FineTuneSetting(FineTuneMode::kAll, spec.setup, 512, 4.0, 2.0, epochs), segment);
          continue;
        }
        for (double dt : dts) AddIfPossible(e, FineTuneSetting(FineTuneMode::kAll, spec.setup, 512, 4.0, dt, epochs), segment);
      }
      break;
    }
    case ExperimentKind::kTable2: {
      e.title = "Table II: MAE of the methods with ideal and self-supervised (SSL) labels, 512 and 128 samples";
      const std::vector<FineTuneMode> methods =
          quick ? std::vector<FineTuneMode>{FineTuneMode::kAll, FineTuneMode::kBiasOnly}
                : std::vector<FineTuneMode>{FineTuneMode::kAll, FineTuneMode::kBatchNormOnly,
                                            FineTuneMode::kLastLayerOnly, FineTuneMode::kBiasOnly};
      for (FineTuneMode method : methods) {
        // 512: the 128 s segment at 4 Hz; 128: the same segment at 1 Hz.
        AddIfPossible(e, FineTuneSetting(method, LabelSetup::kIdeal, 512, 512 / segment, 2.0, epochs), segment);
        AddIfPossible(e, FineTuneSetting(method, LabelSetup::kIdeal, 128, 128 / segment, 2.0, epochs), segment);
        // SSL (the paper: "the latter two scenarios ... for 512 and 128 samples", dt 2 s):
        // t32+sc on the 512 frames; t32+sc128 on 128 subject-still frames of them.
        AddIfPossible(e, FineTuneSetting(method, LabelSetup::kT32Sc, 512, 512 / segment, 2.0, epochs), segment);
        RunSettings ssl128 = FineTuneSetting(method, LabelSetup::kT32Sc128, 512, 512 / segment, 2.0, epochs);
        ssl128.set_size = 128;
        AddIfPossible(e, ssl128, segment);
      }
      break;
    }
    case ExperimentKind::kSweep: {
      e.title = "Hyper-parameter sweep: MAE per method, labels, set size, rate, lr, epochs, lambda_sc and dt";
      AddSweep(e, options.sweep, segment);
      break;
    }
  }
  return e;
}

}  // namespace nanotune::experiments
