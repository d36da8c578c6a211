// `nanotune finetune` and `nanotune evaluate`: the paper's protocol on flight logs
// (docs/flight_logs.md). `nanotune pretrain` is in cmd_pretrain.cc.
#include <cstdio>
#include <iostream>
#include <optional>
#include <utility>

#include <nlohmann/json.hpp>

#include "apps/nanotune/candidate_report.h"
#include "apps/nanotune/cli_util.h"
#include "apps/nanotune/command.h"
#include "apps/nanotune/finetune_flags.h"
#include "apps/nanotune/int8_runs.h"
#include "core/data/acquisition.h"
#include "core/nn/onnx_io.h"
#include "core/train/candidate_check.h"
#include "core/train/finetune.h"
#include "core/train/method_choice.h"

namespace nanotune::apps {
namespace {

using nlohmann::json;

// The metrics printers shared with the int8 paths (apps/nanotune/int8_runs.h).
constexpr auto* MetricsJson = &RegressionJson;
constexpr auto* PrintMetrics = &PrintRegression;

CommandRunner SetupFinetune(CLI::App& app) {
  struct Options : FineTuneFlags {
    std::string model, flight, out, bn = "running", optimizer = "adam", precision = "fp32";
    int segment_start = -1;
    double eps = 1e-8, momentum = 0.0;
    std::vector<double> betas = {0.9, 0.999};
    bool force = false, no_check = false;
    double holdback = 0.25;
    double still_turn_rate = data::StillOptions{}.max_turn_rate_radps;
    std::string still_pairs = "within-run";
    bool task_whole_runs = true;
    double carry_error_s = train::kUserCarryError_s;
  };
  auto opt = std::make_shared<Options>();
  app.add_option("--model", opt->model, "Pretrained ONNX model")->required()->check(CLI::ExistingFile);
  app.add_option("--flight", opt->flight, "Flight log of the deployment (fine-tune and test parts)")
      ->required()->check(CLI::ExistingFile);
  app.add_option("--out", opt->out, "Fine-tuned ONNX model to write")->required();
  // A user's fine-tune lets the check choose the method (measured in docs/results/self-supervision.md).
  opt->method = "auto";
  AddFineTuneFlags(app, *opt);
  app.add_option("--optimizer", opt->optimizer, "adam or sgd (PyTorch's torch.optim semantics)")
      ->capture_default_str()->check(CLI::IsMember({"adam", "sgd"}));
  app.add_option("--betas", opt->betas, "Adam's B1,B2")->delimiter(',')->expected(2)->capture_default_str()
      ->check(RealIn(0, 1, false, /*hi_excluded=*/true));
  app.add_option("--eps", opt->eps, "Adam's eps")->capture_default_str()->check(PositiveAtMost(1));
  app.add_option("--momentum", opt->momentum, "SGD momentum")->capture_default_str()
      ->check(RealIn(0, 1, false, /*hi_excluded=*/true));
  app.add_option("--segment-start", opt->segment_start,
                 "Start the fine-tune segment at this flight frame instead of a random fold")
      ->check(IntegerIn(0, 1000000000));
  app.add_option("--bn", opt->bn, "Batch norm while fine-tuning: running (as on the drone) or batch")
      ->capture_default_str()->check(CLI::IsMember({"running", "batch"}));
  app.add_option("--precision", opt->precision, "fp32, or int8: the integer GAP8 trainer (docs/quant.md)")
      ->capture_default_str();
  app.add_flag("--force", opt->force, "Overwrite --out");
  app.add_option("--holdback", opt->holdback,
                 "The last FRACTION of the fine-tune set is held back for the check, not trained on")
      ->capture_default_str()->check(RealIn(0, 1, /*lo_excluded=*/true, /*hi_excluded=*/true));
  app.add_flag("--no-check", opt->no_check,
               "Train on the whole fine-tune set and write the model without the check (for experiments); by "
               "default a candidate the check refuses is not written (exit " +
                   std::to_string(kCandidateRefusedExit) + ")");
  CLI::Option* method_flag = app.get_option("--method");
  method_flag->description(
      "Fine-tuning method: all, bn, fc, bias, bias_fc, or auto (bn, bias_fc and all, each trained model and its "
      "blend halfway back to the start checked on the held-back frames at a Bonferroni level; the best that passes is "
      "kept; by default, all with --no-check or --precision "
      "int8)");
  app.add_option("--still-turn-rate", opt->still_turn_rate,
                 "Subject-still frames turn at most this fast, rad/s (negative: the paper's speed criterion alone)")
      ->capture_default_str()->check(RealIn(-1, 100));
  app.add_option("--still-pairs", opt->still_pairs,
                 "sc(s128) pairs: both frames in one still run (within-run) or only the first (first-frame, the "
                 "paper's first reading)")
      ->capture_default_str()->check(CLI::IsMember({"within-run", "first-frame"}));
  app.add_flag("--task-whole-runs,!--no-task-whole-runs", opt->task_whole_runs,
               "t(s32): the task loss on every frame of the still runs (or holds) that hold the 32 drawn frames "
               "(the default); --no-task-whole-runs: on the 32 alone, as the paper");
  app.add_option("--carry-error", opt->carry_error_s,
                 "t(s32): frames at most S s from a task frame get the start model's prediction corrected by its "
                 "error at the nearest task frame (0: none, as the paper)")
      ->capture_default_str()->check(CLI::Range(0.0, 3600.0));
  CLI::Option* dt_flag = app.get_option("--dt");
  return [opt, dt_flag, method_flag]() {
    // Everything that can be refused is refused before any work.
    CheckOutputPath(opt->out, opt->force, {opt->model, opt->flight});
    // auto: every method of train::kAutoMethods, the check chooses (core/train/method_choice.h).
    // It needs the float check; without it the default is the paper's all.
    if (method_flag->count() == 0 && (opt->no_check || IsInt8Precision(opt->precision))) opt->method = "all";
    const bool auto_method = opt->method == "auto";
    if (auto_method && opt->no_check) {
      throw std::invalid_argument("--method auto lets the check choose the method, so it cannot run with --no-check");
    }
    if (auto_method && IsInt8Precision(opt->precision)) {
      throw std::invalid_argument("--method auto runs the float trainer; give int8 one method (all, bn, fc, bias, bias_fc)");
    }
    FineTuneFlags flags = *opt;
    if (auto_method) flags.method = "all";
    train::FineTuneOptions options = FineTuneOptionsFromFlags(flags);
    options.optimizer = opt->optimizer == "sgd" ? train::OptimizerKind::kSgd : train::OptimizerKind::kAdam;
    options.beta1 = opt->betas.at(0);
    options.beta2 = opt->betas.at(1);
    options.eps = opt->eps;
    options.momentum = opt->momentum;
    options.batch_norm = opt->bn == "batch" ? nn::BatchNormMode::kBatchStatistics : nn::BatchNormMode::kRunningStatistics;
    // A user's flight, not the paper's protocol: fit the label setup to what the set
    // holds (said in the report's notes), and a dt the user did not choose to the data.
    options.fit_still_counts = true;
    options.choose_dt = dt_flag->count() == 0;
    options.still.max_turn_rate_radps = opt->still_turn_rate;
    options.still_pairs_within_runs = opt->still_pairs == "within-run";
    options.task_whole_runs = opt->task_whole_runs;
    options.carry_error_s = opt->carry_error_s;
    train::CheckFineTuneOptions(options);
    const data::AcquisitionOptions acquisition = AcquisitionFromFlags(*opt);
    const data::Flight flight = LoadFlight(opt->flight);
    const data::FineTuneSplit split = opt->segment_start >= 0
                                          ? data::AcquireFineTuneSplit(flight, acquisition, opt->segment_start)
                                          : data::AcquireFineTuneFolds(flight, acquisition).at(opt->fold);
    std::vector<int> train_frames = split.finetune, held_back;
    if (!opt->no_check) {
      train::HoldBackSplit holdback = train::SplitHoldBack(split.finetune, opt->holdback);
      train_frames = std::move(holdback.train);
      held_back = std::move(holdback.held_back);
    }
    train::BuildFineTuneItems(flight, train_frames, options);  // fails here, before any work, if impossible
    const train::CandidateCheckOptions check_options{.dt_s = options.dt_s, .seed = options.seed,
                                                     .threads = options.threads};
    if (IsInt8Precision(opt->precision)) {
      return FinetuneInt8(opt->model, opt->out, opt->force, flight, opt->flight, split, train_frames, held_back,
                          check_options, options);
    }
    const nn::Model base = nn::ImportOnnx(opt->model);
    nn::Network network(base);
    network.set_threads(opt->threads);
    std::printf("fine-tune set: %zu frames from [%d, %d) of %s (%zu trained on, %zu held back for the check); "
                "test part: %zu frames\n",
                split.finetune.size(), split.segment_begin, split.segment_end, opt->flight.c_str(),
                train_frames.size(), held_back.size(), split.test.size());
    const bool test_labelled = !split.test.empty() && flight.samples[split.test.front()].label.has_value();
    if (test_labelled) PrintMetrics("before fine-tuning", train::Evaluate(network, flight, split.test));
    const auto train_with = [&](nn::FineTuneMode method) {
      nn::Network trained(base);
      trained.set_threads(opt->threads);
      train::FineTuneOptions o = options;
      o.method = method;
      train::FineTuneReport report = train::FineTune(trained, flight, train_frames, o);
      for (const std::string& note : report.notes) std::printf("note: %s\n", note.c_str());
      std::printf("fine-tuned %s on %d task frames + %d pairs in %.1f s (kept %.1f kB per frame for backward)\n",
                  std::string(nn::ToString(method)).c_str(), report.task_items, report.pairs,
                  report.training.seconds, report.training.kept_bytes_per_frame / 1024.0);
      return std::pair<nn::Model, train::FineTuneReport>(trained.model(), std::move(report));
    };
    std::optional<train::CandidateCheck> check;
    if (auto_method) {
      const train::MethodChoice choice =
          train::ChooseMethod(base, flight, held_back, train::kAutoMethods, train_with, check_options);
      for (const train::MethodTrial& trial : choice.trials) std::printf("check %s\n", trial.check.message.c_str());
      std::printf("method auto: %s\n", choice.best().Name().c_str());
      network = nn::Network(choice.model);
      check = choice.best().check;
    } else {
      network = nn::Network(train_with(options.method).first);
      if (!opt->no_check) check = train::CheckCandidate(base, network.model(), flight, held_back, check_options);
    }
    network.set_threads(opt->threads);
    // Evaluated before writing: a model whose predictions are not finite is never saved.
    std::optional<train::Evaluation> after;
    if (test_labelled) after = train::EvaluateModel(network, flight, split.test);
    if (after) {
      PrintMetrics("after fine-tuning", after->metrics);
      if (after->degeneration.degenerate) std::printf("warning: %s\n", after->degeneration.message.c_str());
    }
    if (check) {
      PrintCandidateCheck(*check);
      if (!check->passed) {
        std::printf("not written: the check refused the candidate (--no-check writes it anyway)\n");
        return kCandidateRefusedExit;
      }
    }
    nn::ExportOnnx(network.model(), opt->out, opt->force ? Overwrite::kYes : Overwrite::kNo);
    std::printf("-> %s\n", opt->out.c_str());
    return 0;
  };
}

CommandRunner SetupEvaluate(CLI::App& app) {
  struct Options {
    std::string model, flight, precision = "fp32";
    bool json = false;
    int threads = 2;
  };
  auto opt = std::make_shared<Options>();
  app.add_option("--model", opt->model, "ONNX model")->required()->check(CLI::ExistingFile);
  app.add_option("--flight", opt->flight, "Flight log with labels (motion capture)")->required()->check(CLI::ExistingFile);
  AddThreadsOption(app, opt->threads);
  app.add_flag("--json", opt->json, "Print JSON");
  app.add_option("--precision", opt->precision,
                 "fp32, or int8: the integer path (an ONNX model is quantized on the flight; a .ntq file is loaded)")
      ->capture_default_str();
  return [opt]() {
    const data::Flight flight = LoadFlight(opt->flight);
    const std::vector<int> frames = train::LabelledFrames(flight);
    if (frames.empty()) throw std::invalid_argument(opt->flight + " has no labelled frames (no motion capture)");
    if (IsInt8Precision(opt->precision)) {
      return EvaluateInt8(opt->model, opt->flight, flight, frames, opt->threads, opt->json);
    }
    nn::Network network(nn::ImportOnnx(opt->model));
    network.set_threads(opt->threads);
    const train::Evaluation e = train::EvaluateModel(network, flight, frames);  // throws on a non-finite pose
    if (opt->json) {
      json out = MetricsJson(e.metrics);
      out["model"] = opt->model;
      out["flight"] = opt->flight;
      out["degenerate"] = e.degeneration.degenerate;
      out["degeneration"] = e.degeneration.message;
      std::cout << DumpJson(out) << std::endl;
    } else {
      PrintMetrics(opt->flight, e.metrics);
      if (e.degeneration.degenerate) std::printf("warning: %s\n", e.degeneration.message.c_str());
    }
    return 0;
  };
}

NANOTUNE_REGISTER_COMMAND("finetune", "Fine-tune a model on a deployment flight (ideal or self-supervised labels)",
                          SetupFinetune);
NANOTUNE_REGISTER_COMMAND("evaluate", "MAE and R^2 of a model on a labelled flight", SetupEvaluate);

}  // namespace
}  // namespace nanotune::apps
