// `nanotune compare`: the float (GAP9) path and the integer (GAP8) path fine-tuned
// on the same frames, in the same order, with the same augmentation, side by side:
// MAE and R^2 per output before and after, the gap between the paths, host time per
// epoch, kept bytes, and the same run's time and energy on the drone (GAP8 integer
// kernels against GAP8 soft-float and GAP9 float). docs/quant.md.
#include <cstdio>
#include <iostream>

#include <nlohmann/json.hpp>

#include "apps/nanotune/cli_util.h"
#include "apps/nanotune/command.h"
#include "apps/nanotune/finetune_flags.h"
#include "apps/nanotune/int8_runs.h"
#include "core/nn/onnx_io.h"
#include "gapmodel/chip.h"
#include "gapmodel/paper_table2.h"
#include "gapmodel/planner.h"
#include "gapmodel/step_cost.h"
#include "gapmodel/time_model.h"
#include "quant/int_finetune.h"

namespace nanotune::apps {
namespace {

using nlohmann::json;

struct PathResult {
  data::RegressionMetrics before, after;
  double host_s_per_epoch = 0;
  double kept_bytes_per_frame = 0;
  int64_t frames_per_epoch = 0;
};

json PathJson(const PathResult& r) {
  return {{"before", RegressionJson(r.before)},
          {"after", RegressionJson(r.after)},
          {"host_s_per_epoch", r.host_s_per_epoch},
          {"kept_bytes_per_frame", r.kept_bytes_per_frame}};
}

PathResult FromReport(const train::FineTuneReport& report, int epochs) {
  PathResult r;
  r.host_s_per_epoch = epochs > 0 ? report.training.seconds / epochs : 0;
  r.kept_bytes_per_frame = report.training.kept_bytes_per_frame;
  r.frames_per_epoch = epochs > 0 ? report.training.frames / epochs : 0;
  return r;
}

json EstimateJson(const gapmodel::FittedRun& fitted, const gapmodel::Chip& chip, const std::string& arithmetic) {
  const gapmodel::RunEstimate& e = fitted.run;
  return {{"soc", chip.name},       {"arithmetic", arithmetic},       {"seconds", e.seconds},
          {"joules", e.joules},     {"flight_time_share", e.flight_time_share},
          {"battery_share", e.battery_share}, {"optimizer_steps", e.optimizer_steps},
          {"memory", gapmodel::ToJson(fitted.memory)}};
}

CommandRunner SetupCompare(CLI::App& app) {
  struct Options : FineTuneFlags {
    std::string model, flight;
    bool json = false;
  };
  auto opt = std::make_shared<Options>();
  app.add_option("--model", opt->model, "Pretrained ONNX model")->required()->check(CLI::ExistingFile);
  app.add_option("--flight", opt->flight, "Flight log of the deployment")->required()->check(CLI::ExistingFile);
  AddFineTuneFlags(app, *opt);
  app.add_flag("--json", opt->json, "Print one JSON object");
  return [opt]() {
    train::FineTuneOptions options = FineTuneOptionsFromFlags(*opt);
    const data::AcquisitionOptions acquisition = AcquisitionFromFlags(*opt);
    const data::Flight flight = LoadFlight(opt->flight);
    const data::FineTuneSplit split = data::AcquireFineTuneFolds(flight, acquisition).at(opt->fold);
    train::BuildFineTuneItems(flight, split.finetune, options);  // fails here, before any work, if impossible
    if (split.test.empty() || !flight.samples[split.test.front()].label) {
      throw std::invalid_argument(opt->flight + ": the test part has no labels (motion capture); compare needs them");
    }
    const nn::Model float_model = nn::ImportOnnx(opt->model);

    nn::Network network(float_model);
    network.set_threads(opt->threads);
    const data::RegressionMetrics float_before = train::Evaluate(network, flight, split.test);
    options.label = "compare fp32";
    PathResult fp = FromReport(train::FineTune(network, flight, split.finetune, options), opt->epochs);
    fp.before = float_before;
    fp.after = train::Evaluate(network, flight, split.test);

    quant::IntModel model = quant::QuantizeOnFlight(float_model, flight, split.finetune);
    const data::RegressionMetrics int_before = quant::EvaluateIntModel(model, flight, split.test, opt->threads).metrics;
    options.label = "compare int8";
    PathResult q = FromReport(quant::FineTuneInt(model, float_model, flight, split.finetune, options), opt->epochs);
    q.before = int_before;
    q.after = quant::EvaluateIntModel(model, flight, split.test, opt->threads).metrics;

    // The drone: the same run (frames per epoch x epochs, Adam every batch).
    const gapmodel::StepCost step = gapmodel::ComputeStepCost(float_model.spec, options.method);
    const gapmodel::EfficiencyModel& efficiency = gapmodel::PaperCalibration().model;
    const gapmodel::Chip gap8 = gapmodel::BuiltinChip("gap8"), gap9 = gapmodel::BuiltinChip("gap9");
    const gapmodel::Chip gap8_int = gapmodel::WithInt8Kernels(gap8);
    // At the batch and set placement that fit the chip's memory (int8 activations on the
    // integer path, fp32 on the float ones).
    auto estimate = [&](const gapmodel::Chip& chip, gapmodel::Precision activations) {
      return gapmodel::EstimateFittedRun(float_model.spec, step, fp.frames_per_epoch, opt->epochs, opt->batch,
                                         activations, chip, efficiency);
    };
    const gapmodel::FittedRun e_int = estimate(gap8_int, gapmodel::Precision::kInt8),
                              e_soft = estimate(gap8, gapmodel::Precision::kFp32),
                              e_gap9 = estimate(gap9, gapmodel::Precision::kFp32);
    const double float_reduction = fp.before.mean_mae - fp.after.mean_mae;
    const double int_reduction = q.before.mean_mae - q.after.mean_mae;
    const double reduction_ratio = float_reduction != 0 ? int_reduction / float_reduction : 0;
    const std::string assumptions =
        "GAP8 int8 at the chip file's int8_mac_per_cycle (60% of PULP-NN's 15.5 MAC/cycle forward, half that for "
        "int16-error backward passes); soft-float and GAP9 from the Table II calibration; paper MAC counting; " +
        std::to_string(fp.frames_per_epoch) + " frames x " + std::to_string(opt->epochs) + " epochs, Adam every " +
        std::to_string(opt->batch) + " items (or the largest batch that fits the chip's memory); the set streamed "
        "from flash is not timed";

    if (opt->json) {
      const json out = {
          {"model", opt->model},
          {"flight", opt->flight},
          {"method", opt->method},
          {"labels", opt->labels},
          {"finetune_frames", split.finetune.size()},
          {"test_frames", split.test.size()},
          {"float", PathJson(fp)},
          {"int8", PathJson(q)},
          {"gap", {{"after_mae", q.after.mean_mae - fp.after.mean_mae},
                   {"before_mae", q.before.mean_mae - fp.before.mean_mae},
                   {"mae_reduction_ratio", reduction_ratio}}},
          {"drone",
           {{"gap8_int8", EstimateJson(e_int, gap8_int, "integer kernels")},
            {"gap8_soft_float", EstimateJson(e_soft, gap8, "software floating point")},
            {"gap9_float", EstimateJson(e_gap9, gap9, "hardware floating point")},
            {"assumptions", assumptions}}}};
      std::cout << out.dump(2) << std::endl;
      return 0;
    }
    std::printf("compare %s, labels %s: %zu fine-tune frames, %zu test frames of %s\n", opt->method.c_str(),
                opt->labels.c_str(), split.finetune.size(), split.test.size(), opt->flight.c_str());
    PrintRegression("fp32 before", fp.before);
    PrintRegression("fp32 after", fp.after);
    PrintRegression("int8 before", q.before);
    PrintRegression("int8 after", q.after);
    std::printf("MAE reduction: fp32 %.4f, int8 %.4f (int8 reaches %.0f%% of fp32's); after-MAE gap %+.4f\n",
                float_reduction, int_reduction, 100 * reduction_ratio, q.after.mean_mae - fp.after.mean_mae);
    std::printf("host: fp32 %.2f s/epoch, kept %.1f kB/frame; int8 %.2f s/epoch, kept %.1f kB/frame\n",
                fp.host_s_per_epoch, fp.kept_bytes_per_frame / 1024, q.host_s_per_epoch, q.kept_bytes_per_frame / 1024);
    for (const auto& [name, e] : {std::pair{"GAP8 int8 kernels", e_int}, std::pair{"GAP8 soft-float", e_soft},
                                  std::pair{"GAP9 float", e_gap9}}) {
      std::printf("drone %-18s %8.1f s  %6.2f J  (%5.1f%% of the flight); memory: %s\n", name, e.run.seconds,
                  e.run.joules, 100 * e.run.flight_time_share, e.memory.Summary().c_str());
    }
    std::printf("assumptions: %s\n", assumptions.c_str());
    return 0;
  };
}

NANOTUNE_REGISTER_COMMAND("compare", "Fine-tune the float and the integer (GAP8) path on the same frames, side by side",
                          SetupCompare);

}  // namespace
}  // namespace nanotune::apps
