// `nanotune cost`: what a fine-tuning run costs on GAP8/GAP9 (parameters, stored
// activations, MACs, time, energy, memory plan), and `--table2`: the paper's
// Table II reproduced beside the published figures.
#include <cstdio>
#include <iostream>
#include <memory>
#include <string>

#include <nlohmann/json.hpp>

#include "apps/nanotune/cli_util.h"
#include "apps/nanotune/command.h"
#include "core/nn/model_spec.h"
#include "core/nn/finetune_mode.h"
#include "gapmodel/memory_plan.h"
#include "gapmodel/paper_table2.h"
#include "gapmodel/planner.h"
#include "gapmodel/run_inputs.h"
#include "gapmodel/step_cost.h"
#include "gapmodel/time_model.h"
#include "gapmodel/units.h"

namespace nanotune::apps {
namespace {

using namespace nanotune::gapmodel;
using nlohmann::json;

struct CostOptions {
  bool table2 = false;
  bool json_output = false;
  bool layers = false;
  std::string method = "all";
  int64_t size = 512;
  int epochs = 5;
  int64_t batch = 32;
  std::string precision = "fp32";
  std::string model;  // ONNX file; empty: nn::FrontnetSpec()
  std::string soc;
  std::string soc_file;
  std::string dram;
};

double Relative(double ours, double paper) { return 100.0 * (ours / paper - 1); }

// To `out`: stdout for the text table, stderr under --json (stdout stays a JSON list).
void PrintCalibration(const Calibration& c, std::FILE* out) {
  const EfficiencyModel& m = c.model;
  std::fprintf(out, "Efficiency model, least squares on the 16 Table II times (relative error):\n");
  std::fprintf(out, "  MAC/cycle per cluster core with FPU: forward %.4f, input gradient %.4f, weight gradient %.4f\n",
              m.per_core.forward, m.per_core.input_grad, m.per_core.weight_grad);
  std::fprintf(out, "  soft-float factor (no FPU): %.3f\n", m.soft_float_factor);
  for (const char* name : {"gap9", "gap8"}) {
    const MacRates r = m.ClusterRates(BuiltinChip(name));
    std::fprintf(out, "  %s cluster: %.3f / %.3f / %.3f MAC/cycle\n", name, r.forward, r.input_grad, r.weight_grad);
  }
  std::fprintf(out, "  largest |relative error|: %.2f%%\n", 100 * c.max_abs_relative_error);
}

int RunTable2(const CostOptions& options, const nn::ModelSpec& spec) {
  const Calibration& calibration = PaperCalibration();
  const auto rows = ReproduceTable2(spec, calibration.model);
  if (options.json_output) {
    std::cout << DumpJson(ToJson(rows)) << "\n";
    PrintCalibration(calibration, stderr);
    return 0;
  }
  std::printf("Table II reproduced (%s, %d epochs); each cell: ours  paper  (difference)\n", spec.name.c_str(),
              kPaperEpochs);
  std::printf("%-6s %5s | %-24s | %-24s | %-22s | %-22s | %-24s | %s\n", "method", "size", "params [k]",
              "activations [kB/frame]", "MMAC/frame (tight)", "GAP9 time [s]", "GAP8 time [s]", "");
  for (const auto& r : rows) {
    const PaperTable2Row& p = r.paper;
    std::printf("%-6s %5lld | %6.1f %6.1f (%+6.1f%%) | %6.1f %6.1f (%+7.1f%%) | %5.1f %5.1f (%+4.1f%%) %4.1f"
                " | %6.1f %5.0f (%+5.1f%%) | %7.1f %6.0f (%+5.1f%%) | %s / %s\n",
                std::string(nn::ToString(p.mode)).c_str(), static_cast<long long>(p.size), r.params * 1e-3,
                p.params_k, Relative(r.params * 1e-3, p.params_k), r.activations_kb, p.activations_kb,
                Relative(r.activations_kb, p.activations_kb), r.mmac_per_frame, p.mmac_per_frame,
                Relative(r.mmac_per_frame, p.mmac_per_frame), r.mmac_per_frame_tight, r.gap9_seconds,
                p.gap9_seconds, Relative(r.gap9_seconds, p.gap9_seconds), r.gap8_seconds, p.gap8_seconds,
                Relative(r.gap8_seconds, p.gap8_seconds), FormatClock(r.gap9_seconds).c_str(),
                FormatClock(r.gap8_seconds).c_str());
  }
  std::printf("Params and MMAC/frame differ from the paper only by its rounding to 0.1. Activations count one\n"
              "byte per stored value plus bit masks; for bias the paper's 0.8 kB cannot hold the ReLU masks\n"
              "and max-pool indices its backward pass needs (docs/gapmodel.md).\n\n");
  PrintCalibration(calibration, stdout);
  return 0;
}

json LayersJson(const StepCost& step) {
  json layers = json::array();
  for (const LayerCost& l : step.layers) {
    layers.push_back({{"name", l.name},
                      {"kind", std::string(nn::ToString(l.kind))},
                      {"params", l.params},
                      {"trainable_params", l.trainable_params},
                      {"backward_crosses", l.backward_crosses},
                      {"stored", l.stored_what},
                      {"stored_elements", l.stored.elements},
                      {"stored_mask_bits", l.stored.mask_bits},
                      {"macs",
                       {{"forward", l.macs.forward},
                        {"bn_forward", l.macs.bn_forward},
                        {"input_grad", l.macs.input_grad},
                        {"input_grad_tight", l.macs.input_grad_tight},
                        {"bn_input_grad", l.macs.bn_input_grad},
                        {"weight_grad", l.macs.weight_grad},
                        {"bn_weight_grad", l.macs.bn_weight_grad}}}});
  }
  return layers;
}

void PrintLayers(const StepCost& step) {
  std::printf("\n%-12s %-11s %8s %8s %-14s %8s %6s %10s %10s %10s %10s %8s %8s\n", "layer", "kind", "params",
              "trained", "stores", "values", "bits", "fwd", "in-grad", "(tight)", "w-grad", "bn-fwd", "bn-bwd");
  for (const LayerCost& l : step.layers) {
    std::printf("%-12s %-11s %8lld %8lld %-14s %8lld %6lld %10lld %10lld %10lld %10lld %8lld %8lld\n",
                l.name.c_str(), std::string(nn::ToString(l.kind)).c_str(), static_cast<long long>(l.params),
                static_cast<long long>(l.trainable_params), l.stored_what.c_str(),
                static_cast<long long>(l.stored.elements), static_cast<long long>(l.stored.mask_bits),
                static_cast<long long>(l.macs.forward), static_cast<long long>(l.macs.input_grad),
                static_cast<long long>(l.macs.input_grad_tight), static_cast<long long>(l.macs.weight_grad),
                static_cast<long long>(l.macs.bn_forward),
                static_cast<long long>(l.macs.bn_input_grad + l.macs.bn_weight_grad));
  }
}

int RunCost(const CostOptions& options, const nn::ModelSpec& spec) {
  const nn::FineTuneMode mode = nn::ParseFineTuneMode(options.method);
  const Precision precision = ParsePrecision(options.precision);
  // int8: the integer trainer's kernels (quant/), at the chip's int8 rates.
  const Chip resolved = ResolveChip(options.soc, options.soc_file, options.dram);
  const Chip chip = precision == Precision::kInt8 ? WithInt8Kernels(resolved) : resolved;
  const EfficiencyModel& model = PaperCalibration().model;
  const StepCost step = ComputeStepCost(spec, mode);
  const RunEstimate steps_only = EstimateRun(step, options.size, options.epochs, 0, chip, model);
  const RunEstimate run = EstimateRun(step, options.size, options.epochs, options.batch, chip, model);
  const RunEstimate tight = EstimateRun(step, options.size, options.epochs, options.batch, chip, model,
                                        Counting::kTight);
  // The run that fits (a smaller batch, the set streamed from flash), when the request does not.
  const FittedRun fitted_run =
      EstimateFittedRun(spec, step, options.size, options.epochs, options.batch, precision, chip, model);
  const MemoryFit& fit = fitted_run.memory;
  const RunEstimate& fitted = fitted_run.run;
  const MemoryPlan& memory = fit.requested;

  if (options.json_output) {
    const json out = {
        {"model", spec.name},
        {"method", options.method},
        {"size", options.size},
        {"epochs", options.epochs},
        {"batch", options.batch},
        {"soc", ToJson(chip)},
        {"params", step.params},
        {"trainable_params", step.trainable_params},
        {"activations",
         {{"elements_per_frame", step.stored.elements},
          {"mask_bits_per_frame", step.stored.mask_bits},
          {"kb_per_frame", step.stored.Bytes(Precision::kInt8) / 1024.0},
          {"bytes_per_frame_fp32", step.stored.Bytes(Precision::kFp32)},
          {"bytes_per_frame_fp16", step.stored.Bytes(Precision::kFp16)},
          {"bytes_per_frame_int8", step.stored.Bytes(Precision::kInt8)}}},
        {"mmac_per_frame", step.macs.Total(Counting::kPaper) * 1e-6},
        {"mmac_per_frame_tight", step.macs.Total(Counting::kTight) * 1e-6},
        {"seconds_training_steps", steps_only.seconds},
        {"seconds", run.seconds},
        {"seconds_tight", tight.seconds},
        {"optimizer_steps", run.optimizer_steps},
        {"joules", run.joules},
        {"flight_time_share", run.flight_time_share},
        {"battery_share", run.battery_share},
        {"memory", ToJson(memory)},
        {"memory_fit", ToJson(fit)},
        {"fitted_seconds", fitted.seconds},
        {"fitted_joules", fitted.joules},
        {"layers", LayersJson(step)},
    };
    std::cout << DumpJson(out) << "\n";
    return memory.fits() ? 0 : 2;
  }
  std::printf("%s, method %s, %lld frames x %d epochs, batch %lld, on %s (%.0f MHz, %d cores, %s)\n",
              spec.name.c_str(), options.method.c_str(), static_cast<long long>(options.size), options.epochs,
              static_cast<long long>(options.batch), chip.name.c_str(), chip.cluster_clock_hz * 1e-6,
              chip.cluster_cores,
              precision == Precision::kInt8 ? "integer kernels" : chip.has_fpu() ? "FPU" : "soft-float");
  std::printf("  parameters        %lld, trained %lld (%.2f%%)\n", static_cast<long long>(step.params),
              static_cast<long long>(step.trainable_params), 100.0 * step.trainable_params / step.params);
  std::printf("  stored per frame  %lld values + %lld mask bits = %.1f kB at 1 B/value; %s fp32, %s fp16\n",
              static_cast<long long>(step.stored.elements), static_cast<long long>(step.stored.mask_bits),
              step.stored.Bytes(Precision::kInt8) / 1024.0,
              FormatByteCount(step.stored.Bytes(Precision::kFp32)).c_str(),
              FormatByteCount(step.stored.Bytes(Precision::kFp16)).c_str());
  const MacCounts& m = step.macs;
  std::printf("  MAC per frame     %.3f M (paper counting), %.3f M (tight); forward %lld + BN %lld, input grad %lld"
              " (tight %lld) + BN %lld, weight grad %lld + BN gamma %lld\n",
              m.Total(Counting::kPaper) * 1e-6, m.Total(Counting::kTight) * 1e-6, static_cast<long long>(m.forward),
              static_cast<long long>(m.bn_forward), static_cast<long long>(m.input_grad),
              static_cast<long long>(m.input_grad_tight), static_cast<long long>(m.bn_input_grad),
              static_cast<long long>(m.weight_grad), static_cast<long long>(m.bn_weight_grad));
  std::printf("  time              %.1f s (%s) training steps; %.1f s with %lld Adam updates; %.1f s tight counting\n",
              steps_only.seconds, FormatClock(steps_only.seconds).c_str(), run.seconds,
              static_cast<long long>(run.optimizer_steps), tight.seconds);
  std::printf("  energy            %.2f J at %.0f mW: %.1f%% of a %.0f s flight, %.3f%% of the battery\n", run.joules,
              chip.power_watts * 1e3, 100 * run.flight_time_share, chip.flight_seconds, 100 * run.battery_share);
  std::printf("  memory (%s activations):\n", std::string(ToString(precision)).c_str());
  for (const Placement& p : memory.placements) {
    std::printf("    %-20s %16s  %s\n", p.item.name.c_str(), FormatByteCount(p.item.bytes).c_str(),
                p.placed ? std::string(ToString(p.level)).c_str()
                         : ("DOES NOT FIT: " + FormatByteCount(p.overflow_bytes) + " over " +
                            std::string(ToString(p.level))).c_str());
  }
  for (MemoryLevel level : {MemoryLevel::kL1, MemoryLevel::kL2, MemoryLevel::kDram}) {
    const int l = static_cast<int>(level);
    std::printf("    %-5s used %s of %s\n", std::string(ToString(level)).c_str(),
                FormatBytesShort(memory.used[l]).c_str(), FormatBytesShort(memory.capacity[l]).c_str());
  }
  std::printf("  chip memory       %s\n", fit.Summary().c_str());
  if (!fit.requested_fits && fit.fits) {
    std::printf("  the plan that fits: batch %lld, %s: %.1f s (%s), %.2f J, %.1f%% of the flight%s\n",
                static_cast<long long>(fit.batch), fit.set_in_flash ? "set streamed from flash" : "set in DRAM",
                fitted.seconds, FormatClock(fitted.seconds).c_str(), fitted.joules, 100 * fitted.flight_time_share,
                fit.set_in_flash ? " (flash reads not timed)" : "");
  }
  if (options.layers) PrintLayers(step);
  return memory.fits() ? 0 : 2;
}

CommandRunner SetupCost(CLI::App& app) {
  auto options = std::make_shared<CostOptions>();
  app.add_flag("--table2", options->table2, "Reproduce the paper's Table II beside its figures");
  app.add_flag("--json", options->json_output, "Print JSON");
  app.add_flag("--layers", options->layers, "Also print the per-layer costs");
  app.add_option("--model", options->model, "ONNX model (default: the built-in PULP-Frontnet description)")
      ->check(CLI::ExistingFile);
  app.add_option("--method", options->method, "Fine-tuning method: all, bn, fc, bias, bias_fc")
      ->capture_default_str();
  app.add_option("--size", options->size, "Fine-tuning set size, frames")->capture_default_str()
      ->check(IntegerIn(1, 1000000));
  app.add_option("--epochs", options->epochs, "Epochs")->capture_default_str()->check(IntegerIn(1, 100000));
  app.add_option("--batch", options->batch, "Batch size (memory plan, optimizer steps)")->capture_default_str()
      ->check(IntegerIn(1, 65536));
  app.add_option("--precision", options->precision,
                 "Stored activations: fp32, fp16, int8 (int8 also times the integer kernels, docs/quant.md)")
      ->capture_default_str();
  app.add_option("--soc", options->soc, "Built-in SoC: gap8 or gap9 (default gap9)");
  app.add_option("--soc-file", options->soc_file, "A chip description file (JSON, like gapmodel/chips/gap9.json)")
      ->check(CLI::ExistingFile);
  app.add_option("--dram", options->dram, "Override the off-chip DRAM size, e.g. 8MiB");
  return [options]() {
    const nn::ModelSpec spec = LoadModelSpec(options->model);
    return options->table2 ? RunTable2(*options, spec) : RunCost(*options, spec);
  };
}

NANOTUNE_REGISTER_COMMAND("cost", "What a fine-tuning run costs on GAP8/GAP9; --table2 reproduces Table II",
                          SetupCost);

}  // namespace
}  // namespace nanotune::apps
