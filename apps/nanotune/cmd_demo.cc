// `nanotune demo`: the project's main job on built-in defaults. Simulates a flight
// in a new room with a new person, loads the shipped sim-pretrained Frontnet, and
// fine-tunes it as the drone would: self-supervised (t32+sc128: 32 subject-still
// frames with odometry-propagated targets plus state consistency from noisy
// odometry) and, for comparison, with ideal motion-capture labels.
#include <chrono>
#include <cstdio>
#include <filesystem>
#include <string>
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

CommandRunner SetupDemo(CLI::App& app) {
  struct Options {
    std::string model = DefaultModel();
    int subject = 1, epochs = 5, threads = 2;
    std::string method = "all";
    uint64_t seed = 7;
  };
  auto opt = std::make_shared<Options>();
  app.add_option("--model", opt->model, "Sim-pretrained ONNX model")->capture_default_str();
  app.add_option("--subject", opt->subject, "Field subject 1..3")->capture_default_str()->check(IntegerIn(1, 3));
  app.add_option("--method", opt->method, "Fine-tuning method: all, bn, fc, bias, bias_fc")->capture_default_str();
  app.add_option("--epochs", opt->epochs, "Fine-tuning epochs")->capture_default_str()->check(IntegerIn(1, 100000));
  AddSeedOption(app, opt->seed, "Seed of the flight, the fine-tune segment and training");
  AddThreadsOption(app, opt->threads);
  return [opt]() {
    using Clock = std::chrono::steady_clock;
    const auto start = Clock::now();
    const nn::FineTuneMode method = nn::ParseFineTuneMode(opt->method);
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

    struct Variant {
      const char* title;
      data::LabelSetup labels;
    };
    const Variant variants[] = {{"self-supervised (t32+sc128)", data::LabelSetup::kT32Sc128},
                                {"ideal labels (mocap, t(a))", data::LabelSetup::kIdeal}};
    struct Result {
      std::string name;
      data::RegressionMetrics metrics;
      int64_t frames_per_epoch;  // network inputs, both frames of every pair
      train::CandidateCheck check;
    };
    // As the daemon does: the last quarter of the fine-tune set is held back, and the
    // candidate is offered only if the check on it passes.
    const train::HoldBackSplit holdback = train::SplitHoldBack(split.finetune, 0.25);
    std::vector<Result> results;
    int step_number = 3;
    for (const Variant& v : variants) {
      std::printf("%d. Fine-tuning '%s', %s, %d epochs, on %zu frames (%zu held back for the check)...\n",
                  step_number++, opt->method.c_str(), v.title, opt->epochs, holdback.train.size(),
                  holdback.held_back.size());
      nn::Network network(pretrained);
      train::FineTuneOptions options;
      options.method = method;
      options.labels = v.labels;
      options.epochs = opt->epochs;
      options.seed = opt->seed;
      options.threads = opt->threads;
      options.fit_still_counts = true;
      options.choose_dt = true;
      options.label = data::ToString(v.labels);
      const train::FineTuneReport report = train::FineTune(network, flight, holdback.train, options);
      for (const std::string& note : report.notes) std::printf("   note: %s\n", note.c_str());
      std::printf("   %d task frames, %d state-consistency pairs, %.1f s on this machine\n", report.task_items,
                  report.pairs, report.training.seconds);
      const train::CandidateCheck check = train::CheckCandidate(
          pretrained, network.model(), flight, holdback.held_back,
          {.dt_s = options.dt_s, .seed = opt->seed, .threads = opt->threads});
      PrintCandidateCheck(check, "   ");
      const train::Evaluation after = train::EvaluateModel(network, flight, split.test);
      if (after.degeneration.degenerate) std::printf("   warning: %s\n", after.degeneration.message.c_str());
      results.push_back({std::string("fine-tuned, ") + v.title, after.metrics,
                         report.training.frames / opt->epochs, check});
    }

    std::printf("\nResults on the test part of the flight (%d frames)\n", before.frames);
    std::printf("  %-40s %6s %8s  %6s %6s %6s %6s  %8s  %s\n", "model", "MAE", "vs base", "x", "y", "z", "phi", "R2",
                "check");
    PrintRow("sim-pretrained, no fine-tuning", before, 0.0, "(live)");
    for (const Result& r : results) {
      PrintRow(r.name.c_str(), r.metrics, before.mean_mae, r.check.passed ? "offered" : "refused, not offered");
    }

    const gapmodel::StepCost step = gapmodel::ComputeStepCost(pretrained.spec, method);
    const auto& model = gapmodel::PaperCalibration().model;
    std::printf("\nThe same '%s' fine-tuning runs on the drone (cost model calibrated on Table II):\n",
                opt->method.c_str());
    for (const Result& r : results) {
      std::printf("  %s, %lld frames x %d epochs:\n", r.name.c_str(), static_cast<long long>(r.frames_per_epoch),
                  opt->epochs);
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
