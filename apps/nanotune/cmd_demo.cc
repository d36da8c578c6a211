// `nanotune demo`: the project's main job on built-in defaults. Simulates a flight
// in a new room with a new person, loads the shipped sim-pretrained Frontnet, and
// fine-tunes it as a user's `finetune` would: self-supervised (t32+sc128: 32
// subject-still frames with odometry-propagated targets plus state consistency from
// noisy odometry) and, for comparison, with ideal motion-capture labels; by default
// the check chooses among bn, bias_fc and all (core/train/method_choice.h).
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <string>
#include <span>
#include <tuple>
#include <utility>

#include "apps/nanotune/candidate_report.h"
#include "apps/nanotune/cli_util.h"
#include "apps/nanotune/command.h"
#include "core/data/acquisition.h"
#include "core/nn/onnx_io.h"
#include "core/sim/simulator.h"
#include "core/train/candidate_check.h"
#include "core/train/finetune.h"
#include "core/train/method_choice.h"
#include "apps/nanotune/data_dir.h"
#include "gapmodel/chip.h"
#include "gapmodel/paper_table2.h"
#include "gapmodel/planner.h"
#include "gapmodel/time_model.h"

namespace nanotune::apps {
namespace {

std::string DefaultModel() { return ShippedModelPath().string(); }

void PrintRow(const char* name, const data::RegressionMetrics& m, double baseline_mae, const char* verdict) {
  const double change = baseline_mae > 0 ? 100.0 * (m.mean_mae / baseline_mae - 1.0) : 0.0;
  std::printf("  %-40s %6.3f %+7.1f%%  %6.3f %6.3f %6.3f %6.3f  %7.1f%%  %s\n", name, m.mean_mae, change, m.mae[0],
              m.mae[1], m.mae[2], m.mae[3], 100.0 * m.mean_r2, verdict);
}

struct DemoOptions {
  std::string model = DefaultModel();
  int subject = 1, epochs = 5, threads = 2;
  std::string method = "auto";
  uint64_t seed = 7;
};

struct LabelVariant {
  const char* title;
  data::LabelSetup labels;
};

struct VariantResult {
  std::string name;
  nn::FineTuneMode method = nn::FineTuneMode::kAll;  // the one trained, or the check's choice
  std::string candidate;                             // its name with its blend ("all, blend 0.5")
  data::RegressionMetrics metrics;
  int64_t frames_per_epoch = 0;  // network inputs, both frames of every pair
  train::CandidateCheck check;
};

// One label setup fine-tuned as the daemon does it: trained on the held-back split's
// first three quarters with each of `methods`, each candidate checked on the last
// quarter, and the check's choice (the only one, for one method) evaluated on `test`.
VariantResult FineTuneVariant(const LabelVariant& variant, std::span<const nn::FineTuneMode> methods,
                              const nn::Model& pretrained, const data::Flight& flight,
                              const train::HoldBackSplit& holdback, const std::vector<int>& test,
                              const DemoOptions& opt) {
  train::FineTuneOptions options;
  options.labels = variant.labels;
  options.epochs = opt.epochs;
  options.seed = opt.seed;
  options.threads = opt.threads;
  options.fit_still_counts = true;
  options.choose_dt = true;
  options.task_whole_runs = true;
  options.carry_error_s = train::kUserCarryError_s;
  options.label = data::ToString(variant.labels);
  const auto train_with = [&](nn::FineTuneMode method) {
    nn::Network network(pretrained);
    train::FineTuneOptions o = options;
    o.method = method;
    train::FineTuneReport report = train::FineTune(network, flight, holdback.train, o);
    for (const std::string& note : report.notes) std::printf("   note: %s\n", note.c_str());
    std::printf("   %s: %d task frames, %d state-consistency pairs, %.1f s on this machine\n",
                std::string(nn::ToString(method)).c_str(), report.task_items, report.pairs, report.training.seconds);
    return std::pair(network.model(), std::move(report));
  };
  // One named method is its trained model, checked alone, as `finetune --method` does.
  const std::span<const double> blends = methods.size() > 1 ? std::span<const double>(train::kAutoBlends)
                                                            : std::span<const double>(train::kTrainedOnly);
  const train::MethodChoice choice =
      train::ChooseMethod(pretrained, flight, holdback.held_back, methods, train_with,
                          {.dt_s = options.dt_s, .seed = opt.seed, .threads = opt.threads}, blends);
  if (methods.size() > 1) {
    for (const train::MethodTrial& trial : choice.trials) std::printf("   check %s\n", trial.check.message.c_str());
    std::printf("   method auto: %s\n", choice.best().Name().c_str());
  }
  PrintCandidateCheck(choice.best().check, "   ");
  nn::Network network(choice.model);
  network.set_threads(opt.threads);
  const train::Evaluation after = train::EvaluateModel(network, flight, test);
  if (after.degeneration.degenerate) std::printf("   warning: %s\n", after.degeneration.message.c_str());
  return {std::string("fine-tuned, ") + variant.title, choice.best().method, choice.best().Name(), after.metrics,
          choice.best().report.training.frames / opt.epochs, choice.best().check};
}

CommandRunner SetupDemo(CLI::App& app) {
  auto opt = std::make_shared<DemoOptions>();
  app.add_option("--model", opt->model, "Sim-pretrained ONNX model")->capture_default_str();
  app.add_option("--subject", opt->subject, "Field subject 1..3")->capture_default_str()->check(IntegerIn(1, 3));
  app.add_option("--method", opt->method,
                 "Fine-tuning method: all, bn, fc, bias, bias_fc, or auto (bn, bias_fc and all, each and its blend "
                 "halfway back to the start checked; the best that passes is kept, as `finetune` does)")
      ->capture_default_str();
  app.add_option("--epochs", opt->epochs, "Fine-tuning epochs")->capture_default_str()->check(IntegerIn(1, 100000));
  AddSeedOption(app, opt->seed, "Seed of the flight, the fine-tune segment and training");
  AddThreadsOption(app, opt->threads);
  return [opt]() {
    using Clock = std::chrono::steady_clock;
    const auto start = Clock::now();
    std::vector<nn::FineTuneMode> methods(train::kAutoMethods.begin(), train::kAutoMethods.end());
    if (opt->method != "auto") methods = {nn::ParseFineTuneMode(opt->method)};
    if (!std::filesystem::exists(opt->model)) {
      throw std::runtime_error("no model at " + opt->model +
                               " (make one with `nanotune simulate --preset paper` and `nanotune pretrain`, "
                               "see README)");
    }
    const nn::Model pretrained = nn::ImportOnnx(opt->model);

    std::printf("nanotune demo: self-supervised on-device fine-tuning of PULP-Frontnet\n\n");
    std::printf("1. Simulating a 400 s field flight at 4 Hz: subject %d in a new room, noisy odometry...\n",
                opt->subject);
    sim::FlightSpec spec;
    spec.domain = sim::Domain::kField;
    spec.subject = opt->subject;
    spec.duration_s = 400.0;
    spec.rate_hz = 4.0;
    spec.seed = opt->seed;
    const data::Flight flight = sim::SimulateFlight(spec);

    data::AcquisitionOptions acquisition;  // the paper's: 128 s at 4 Hz = 512 frames, 100-frame gaps
    acquisition.seed = opt->seed;
    const data::FineTuneSplit split = data::AcquireFineTuneFolds(flight, acquisition).front();
    std::printf("2. Fine-tune set: the first minutes of the mission, %zu frames over 128 s; test part %zu frames\n",
                split.finetune.size(), split.test.size());

    nn::Network baseline(pretrained);
    baseline.set_threads(opt->threads);
    const data::RegressionMetrics before = train::Evaluate(baseline, flight, split.test);

    const LabelVariant variants[] = {{"self-supervised (t32+sc128)", data::LabelSetup::kT32Sc128},
                                     {"ideal labels (mocap, t(a))", data::LabelSetup::kIdeal}};
    // As the daemon does: the last quarter of the fine-tune set is held back, and the
    // candidate is offered only if the check on it passes.
    const train::HoldBackSplit holdback = train::SplitHoldBack(split.finetune, 0.25);
    std::vector<VariantResult> results;
    int step_number = 3;
    for (const LabelVariant& v : variants) {
      std::printf("%d. Fine-tuning '%s', %s, %d epochs, on %zu frames (%zu held back for the check)...\n",
                  step_number++, opt->method.c_str(), v.title, opt->epochs, holdback.train.size(),
                  holdback.held_back.size());
      results.push_back(FineTuneVariant(v, methods, pretrained, flight, holdback, split.test, *opt));
    }

    std::printf("\nResults on the test part of the flight (%d frames)\n", before.frames);
    std::printf("  %-40s %6s %8s  %6s %6s %6s %6s  %8s  %s\n", "model", "MAE", "vs base", "x", "y", "z", "phi", "R2",
                "check");
    PrintRow("sim-pretrained, no fine-tuning", before, 0.0, "(live)");
    for (const VariantResult& r : results) {
      const std::string verdict = r.candidate + ": " + (r.check.passed ? "offered" : "refused, not offered");
      PrintRow(r.name.c_str(), r.metrics, before.mean_mae, verdict.c_str());
    }

    const auto& model = gapmodel::PaperCalibration().model;
    std::printf("\nThe same fine-tuning runs on the drone (cost model calibrated on Table II):\n");
    for (const VariantResult& r : results) {
      const gapmodel::StepCost step = gapmodel::ComputeStepCost(pretrained.spec, r.method);
      std::printf("  %s, '%s', %lld frames x %d epochs:\n", r.name.c_str(), std::string(nn::ToString(r.method)).c_str(),
                  static_cast<long long>(r.frames_per_epoch), opt->epochs);
      // GAP8 has no FPU: float through soft-float, or quant/'s integer trainer (docs/quant.md).
      const gapmodel::Chip gap8 = gapmodel::BuiltinChip("gap8");
      using gapmodel::Precision;  // of the stored activations: int8 on the integer path
      const std::tuple<const char*, gapmodel::Chip, Precision> chips[] = {
          {"gap9", gapmodel::BuiltinChip("gap9"), Precision::kFp32},
          {"gap8 soft-float", gap8, Precision::kFp32},
          {"gap8 int8", gapmodel::WithInt8Kernels(gap8), Precision::kInt8}};
      for (const auto& [name, chip, activations] : chips) {
        const gapmodel::RunEstimate run = gapmodel::EstimateRun(step, r.frames_per_epoch, opt->epochs, 0, chip, model);
        std::printf("    %-16s %7.1f s, %6.2f J, %6.1f%% of a 7-minute flight\n", (std::string(name) + ":").c_str(),
                    run.seconds, run.joules, 100.0 * run.flight_time_share);
        // Whether the run's data fit the chip's memory at the fine-tune batch, and the plan that does.
        const gapmodel::FittedRun fitted = gapmodel::EstimateFittedRun(
            pretrained.spec, step, r.frames_per_epoch, opt->epochs, train::FineTuneOptions{}.batch_size, activations,
            chip, model);
        std::printf("      memory: %s", fitted.memory.Summary().c_str());
        if (fitted.memory.fits) std::printf(": %.1f s with Adam every batch", fitted.run.seconds);
        std::printf("\n");
      }
    }
    std::printf("\ndemo finished in %.0f s\n", std::chrono::duration<double>(Clock::now() - start).count());
    return 0;
  };
}

NANOTUNE_REGISTER_COMMAND("demo", "Simulate a field flight, fine-tune the shipped model self-supervised and ideally",
                          SetupDemo);

}  // namespace
}  // namespace nanotune::apps
