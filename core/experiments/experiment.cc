#include "core/experiments/experiment.h"

#include <cmath>
#include <stdexcept>

#include "core/report/markdown.h"

namespace nanotune::experiments {
namespace {

constexpr ExperimentKind kKinds[] = {ExperimentKind::kTable1, ExperimentKind::kSetSize, ExperimentKind::kMethods,
                                     ExperimentKind::kLosses, ExperimentKind::kTable2};

RunSettings FineTuneSetting(nn::FineTuneMode method, data::LabelSetup labels, int size, double rate_hz,
                            double dt_s = 2.0) {
  RunSettings s;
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

}  // namespace

std::string_view ToString(ExperimentKind kind) {
  switch (kind) {
    case ExperimentKind::kTable1: return "table1";
    case ExperimentKind::kSetSize: return "set-size";
    case ExperimentKind::kMethods: return "methods";
    case ExperimentKind::kLosses: return "losses";
    case ExperimentKind::kTable2: return "table2";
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

std::string RunSettings::Describe() const {
  if (!finetune) {
    return std::string("no fine-tuning (") + (start == StartModel::kRealWorld ? "real-world" : "sim") + " model)";
  }
  std::string text = std::string(nn::ToString(method)) + " " + data::ToString(labels) + " " +
                     std::to_string(size) + " @ " + report::FormatShort(rate_hz) + " Hz (" + report::FormatShort(flight_seconds()) + " s)";
  if (data::Spec(labels).state_consistency) text += " dt " + report::FormatShort(dt_s) + " s";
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
  switch (kind) {
    case ExperimentKind::kTable1: {
      e.title = "Table I (sim): no fine-tuning vs ideal fine-tuning, same subject vs other subjects";
      e.cross_subject = true;
      if (options.real_world_model) e.grid.push_back(Baseline(StartModel::kRealWorld));
      AddIfPossible(e, FineTuneSetting(FineTuneMode::kAll, LabelSetup::kIdeal, 512, 4.0), segment);
      break;
    }
    case ExperimentKind::kSetSize: {
      e.title = "Fine-tuning set acquisition: MAE vs set size per acquisition rate (all, ideal)";
      const std::vector<double> rates = quick ? std::vector<double>{1.0, 4.0} : std::vector<double>{0.5, 1.0, 2.0, 4.0};
      const std::vector<int> sizes = quick ? std::vector<int>{32, 128, 512} : std::vector<int>{16, 32, 64, 128, 256, 512};
      for (double rate : rates) {
        for (int size : sizes) AddIfPossible(e, FineTuneSetting(FineTuneMode::kAll, LabelSetup::kIdeal, size, rate), segment);
      }
      break;
    }
    case ExperimentKind::kMethods: {
      e.title = "Fine-tuning methods: MAE vs set size (ideal labels, the whole segment)";
      const std::vector<int> sizes = quick ? std::vector<int>{128, 512} : std::vector<int>{32, 64, 128, 256, 512};
      for (FineTuneMode method : nn::AllFineTuneModes()) {
        // The set spans the whole segment: the paper's finding that a longer flight at a
        // lower rate beats a shorter one at a higher rate.
        for (int size : sizes) AddIfPossible(e, FineTuneSetting(method, LabelSetup::kIdeal, size, size / segment), segment);
      }
      break;
    }
    case ExperimentKind::kLosses: {
      e.title = "Self-supervised losses: MAE vs state-consistency dt per label setup (all, 512 @ 4 Hz)";
      const std::vector<double> dts = quick ? std::vector<double>{1.0, 2.0} : std::vector<double>{0.5, 1.0, 2.0, 4.0};
      for (const data::LabelSetupSpec& spec : data::AllLabelSetups()) {
        if (!spec.state_consistency) {  // dt does not matter: one run, drawn across the dt axis
          AddIfPossible(e, FineTuneSetting(FineTuneMode::kAll, spec.setup, 512, 4.0), segment);
          continue;
        }
        for (double dt : dts) AddIfPossible(e, FineTuneSetting(FineTuneMode::kAll, spec.setup, 512, 4.0, dt), segment);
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
        AddIfPossible(e, FineTuneSetting(method, LabelSetup::kIdeal, 512, 512 / segment), segment);
        AddIfPossible(e, FineTuneSetting(method, LabelSetup::kIdeal, 128, 128 / segment), segment);
        // SSL (the paper: "the latter two scenarios ... for 512 and 128 samples", dt 2 s):
        // t32+sc on the 512 frames; t32+sc128 on 128 subject-still frames of them.
        AddIfPossible(e, FineTuneSetting(method, LabelSetup::kT32Sc, 512, 512 / segment), segment);
        RunSettings ssl128 = FineTuneSetting(method, LabelSetup::kT32Sc128, 512, 512 / segment);
        ssl128.set_size = 128;
        AddIfPossible(e, ssl128, segment);
      }
      break;
    }
  }
  return e;
}

}  // namespace nanotune::experiments
