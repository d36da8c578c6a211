// `nanotune plan`: enumerate fine-tuning methods x set sizes x batch sizes, drop
// what does not fit the chip's memory or the time/energy budget, rank the rest.
#include <algorithm>
#include <cstdio>
#include <iostream>
#include <memory>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "apps/nanotune/cli_util.h"
#include "apps/nanotune/command.h"
#include "core/nn/finetune_mode.h"
#include "gapmodel/paper_table2.h"
#include "gapmodel/planner.h"
#include "gapmodel/run_inputs.h"
#include "gapmodel/units.h"

namespace nanotune::apps {
namespace {

using namespace nanotune::gapmodel;
using nlohmann::json;

struct PlanOptions {
  std::string model;
  std::string soc;
  std::string soc_file;
  std::string dram;
  std::string time;
  double energy_joules = 0;
  std::string results;
  std::vector<std::string> methods = {"all", "bn", "fc", "bias", "bias_fc"};
  std::vector<int64_t> sizes = {32, 64, 128, 256, 512, 1024};
  std::vector<int64_t> batches = {1, 8, 16, 32, 64};
  int epochs = 5;
  std::string precision = "fp32";
  int top = 20;
  bool show_dropped = false;
  bool json_output = false;
};

json CandidateJson(const PlanCandidate& c) {
  json out = {{"method", std::string(nn::ToString(c.mode))},
              {"size", c.size},
              {"batch", c.batch},
              {"seconds", c.run.seconds},
              {"joules", c.run.joules},
              {"flight_time_share", c.run.flight_time_share},
              {"set", c.set_in_flash ? "flash" : "DRAM"},
              {"memory", ToJson(c.memory)}};
  if (c.expected_mae) out["expected_mae"] = *c.expected_mae;
  if (!c.dropped_because.empty()) out["dropped_because"] = c.dropped_because;
  return out;
}

int RunPlan(const PlanOptions& o) {
  PlanRequest request;
  request.spec = LoadModelSpec(o.model);
  request.chip = ResolveChip(o.soc, o.soc_file, o.dram);
  request.efficiency = PaperCalibration().model;
  for (const std::string& m : o.methods) request.methods.push_back(nn::ParseFineTuneMode(m));
  request.sizes = o.sizes;
  request.batches = o.batches;
  request.epochs = o.epochs;
  if (!o.time.empty()) request.max_seconds = ParseDuration(o.time);
  if (o.energy_joules > 0) request.max_joules = o.energy_joules;
  request.activation_precision = ParsePrecision(o.precision);
  // int8 runs on the integer trainer's kernels, as `cost --precision int8` times them.
  if (request.activation_precision == Precision::kInt8) request.chip = WithInt8Kernels(request.chip);
  if (!o.results.empty()) {
    request.expected_mae = ReadResultsCsv(o.results);
    // Every set size with a result is a candidate too.
    for (const auto& [key, mae] : request.expected_mae) {
      if (std::find(request.sizes.begin(), request.sizes.end(), key.second) == request.sizes.end()) {
        request.sizes.push_back(key.second);
      }
    }
  }
  const PlanResult result = Plan(request);

  if (o.json_output) {
    json ranked = json::array(), dropped = json::array();
    for (const auto& c : result.ranked) ranked.push_back(CandidateJson(c));
    for (const auto& c : result.dropped) dropped.push_back(CandidateJson(c));
    std::cout << DumpJson(json{{"soc", ToJson(request.chip)},
                               {"ranked_by", request.expected_mae.empty() ? "energy" : "expected_mae"},
                               {"ranked", ranked},
                               {"dropped", dropped}})
              << "\n";
    return result.ranked.empty() ? 2 : 0;
  }
  std::printf("%s on %s: DRAM %s, L2 %s, L1 %s; %d epochs, %s activations", request.spec.name.c_str(),
              request.chip.name.c_str(), FormatBytesShort(request.chip.dram_bytes).c_str(),
              FormatBytesShort(request.chip.l2_bytes).c_str(), FormatBytesShort(request.chip.l1_bytes).c_str(),
              o.epochs, o.precision.c_str());
  if (request.max_seconds) std::printf(", time <= %.1f s", *request.max_seconds);
  if (request.max_joules) std::printf(", energy <= %.2f J", *request.max_joules);
  std::printf("\n%zu configurations fit, %zu dropped; ranked by %s\n", result.ranked.size(), result.dropped.size(),
              request.expected_mae.empty() ? "energy" : "expected MAE");
  std::printf("%4s %-8s %6s %6s %10s %9s %9s %8s %12s %12s  %s\n", "rank", "method", "size", "batch", "time", "energy",
              "flight", "MAE", "L2 used", "DRAM used", "set");
  for (std::size_t i = 0; i < result.ranked.size() && static_cast<int>(i) < o.top; ++i) {
    const PlanCandidate& c = result.ranked[i];
    char mae[16] = "-";
    if (c.expected_mae) std::snprintf(mae, sizeof mae, "%.3f", *c.expected_mae);
    std::printf("%4zu %-8s %6lld %6lld %10s %7.2f J %8.1f%% %8s %12s %12s  %s\n", i + 1,
                std::string(nn::ToString(c.mode)).c_str(), static_cast<long long>(c.size),
                static_cast<long long>(c.batch), FormatClock(c.run.seconds).c_str(), c.run.joules,
                100 * c.run.flight_time_share, mae, FormatBytesShort(c.memory.used[1]).c_str(),
                FormatBytesShort(c.memory.used[2]).c_str(), c.set_in_flash ? "flash" : "DRAM");
  }
  if (o.show_dropped) {
    for (const PlanCandidate& c : result.dropped) {
      std::printf("dropped %-8s size %5lld batch %3lld: %s\n", std::string(nn::ToString(c.mode)).c_str(),
                  static_cast<long long>(c.size), static_cast<long long>(c.batch), c.dropped_because.c_str());
    }
  }
  return result.ranked.empty() ? 2 : 0;
}

CommandRunner SetupPlan(CLI::App& app) {
  auto o = std::make_shared<PlanOptions>();
  app.add_option("--model", o->model, "ONNX model (default: the built-in PULP-Frontnet description)")
      ->check(CLI::ExistingFile);
  app.add_option("--soc", o->soc, "Built-in SoC: gap8 or gap9 (default gap9)");
  app.add_option("--soc-file", o->soc_file, "A chip description file (JSON)")->check(CLI::ExistingFile);
  app.add_option("--dram", o->dram, "Off-chip DRAM available, e.g. 8MiB (default: the chip's)");
  app.add_option("--time", o->time, "Time budget, e.g. 60s or 2min (default: none)");
  app.add_option("--energy", o->energy_joules, "Energy budget, joules (default: none)")->check(PositiveAtMost(1e9));
  app.add_option("--results", o->results, "CSV of experiment results with columns method,size,mae")
      ->check(CLI::ExistingFile);
  app.add_option("--methods", o->methods, "Methods to consider")->delimiter(',')->capture_default_str();
  app.add_option("--sizes", o->sizes, "Fine-tuning set sizes")->delimiter(',')->capture_default_str()
      ->check(IntegerIn(1, 1000000));
  app.add_option("--batches", o->batches, "Batch sizes")->delimiter(',')->capture_default_str()
      ->check(IntegerIn(1, 65536));
  app.add_option("--epochs", o->epochs, "Epochs")->capture_default_str()->check(IntegerIn(1, 100000));
  app.add_option("--precision", o->precision, "Stored activations: fp32, fp16, int8")->capture_default_str();
  app.add_option("--top", o->top, "Rows to print")->capture_default_str()->check(IntegerIn(1, 1000000));
  app.add_flag("--show-dropped", o->show_dropped, "List dropped configurations with the reason");
  app.add_flag("--json", o->json_output, "Print JSON");
  return [o]() { return RunPlan(*o); };
}

NANOTUNE_REGISTER_COMMAND("plan", "Pick the fine-tuning runs that fit a chip's memory and a time/energy budget",
                          SetupPlan);

}  // namespace
}  // namespace nanotune::apps
