// `nanotune bench train` and `nanotune bench infer`: throughput of the float
// (GAP9-path) network on this machine, as one JSON object each.
#include <algorithm>
#include <chrono>
#include <iostream>
#include <random>

#include <nlohmann/json.hpp>

#include "apps/nanotune/cli_util.h"
#include "apps/nanotune/command.h"
#include "core/nn/network.h"
#include "core/nn/onnx_io.h"
#include "core/train/pose_loss.h"
#include "core/train/trainer.h"
#include "core/util/cpu_isa.h"
#include "gapmodel/step_cost.h"
#include "quant/int_bench.h"

namespace nanotune::apps {
namespace {

using Clock = std::chrono::steady_clock;

nn::Model LoadOrInit(const std::string& path) {
  return path.empty() ? nn::InitModel(nn::FrontnetSpec(), 1) : nn::ImportOnnx(path);
}

// Bytes an inference keeps per frame at its peak: the input and the two largest
// consecutive activations (a layer's input and output), float.
double InferenceBytesPerFrame(const nn::ModelSpec& spec) {
  double largest = static_cast<double>(spec.input.count());
  for (const nn::LayerSpec& layer : spec.layers) largest = std::max(largest, static_cast<double>(layer.output.count()));
  return 4.0 * (static_cast<double>(spec.input.count()) + 2.0 * largest);
}

// Random frames and labels: throughput does not depend on the pixel values.
class RandomFramesObjective : public train::Objective {
 public:
  RandomFramesObjective(const nn::FeatureShape& input, int64_t frames) : input_(input), frames_(frames) {
    std::mt19937_64 rng(3);
    pool_ = nn::Tensor(nn::Shape{64, input.c, input.h, input.w});
    for (int64_t i = 0; i < pool_.size(); ++i) pool_[i] = static_cast<float>(rng() % 256);
    for (int i = 0; i < 64; ++i) {
      labels_.push_back({1.0 + 0.02 * i, 0.01 * (i - 32), 0.005 * (i % 9), 0.05 * (i - 32)});
    }
  }
  int64_t items() const override { return frames_; }
  void MakeBatch(std::span<const int64_t> items, uint64_t, nn::Tensor* images) override {
    images->Resize(nn::Shape{static_cast<int>(items.size()), input_.c, input_.h, input_.w});
    targets_.clear();
    const int64_t per = input_.count();
    for (size_t k = 0; k < items.size(); ++k) {
      const int64_t src = items[k] % 64;
      std::copy(pool_.sample(src), pool_.sample(src) + per, images->sample(k));
      targets_.push_back(labels_[src]);
    }
  }
  double Loss(const nn::Tensor& predictions, nn::Tensor* grad) override {
    return train::PoseL1Loss(predictions, targets_, grad);
  }

 private:
  nn::FeatureShape input_;
  int64_t frames_;
  nn::Tensor pool_;
  std::vector<geometry::Pose4d> labels_;
  std::vector<geometry::Pose4d> targets_;
};

// MACs the float trainer executes per frame for a method: the cost model's tight
// counting of forward, weight gradients and input gradients (batch-norm terms, one
// multiply per element, are left out: they are memory-bound, not MAC work).
int64_t ExecutedTrainingMacs(const nn::ModelSpec& spec, nn::FineTuneMode mode) {
  const gapmodel::MacCounts macs = gapmodel::ComputeStepCost(spec, mode).macs;
  return macs.forward + macs.weight_grad + macs.input_grad_tight;
}

// `bench train --precision int8`: the integer trainer, the same JSON keys.
template <typename Options>
int BenchTrainInt8(const Options& opt, nn::FineTuneMode mode) {
  if (opt.batch_norm != "running") throw std::invalid_argument("--precision int8 folds batch norm: use --bn running");
  const nn::Model model = LoadOrInit(opt.model);
  const quant::IntTrainingTiming t = quant::TimeIntTraining(model, mode, opt.batch, opt.frames, opt.epochs, opt.threads);
  const double fps = t.frames / t.seconds;
  const int64_t macs = ExecutedTrainingMacs(model.spec, mode);
  nlohmann::json out = {{"benchmark", "train"},
                        {"isa", std::string(IsaName(ActiveIsa()))},
                        {"precision", "int8"},
                        {"method", opt.method},
                        {"batch", opt.batch},
                        {"frames", opt.frames},
                        {"epochs", opt.epochs},
                        {"threads", opt.threads},
                        {"batch_norm", opt.batch_norm},
                        {"frames_per_s", fps},
                        {"ms_per_frame", 1e3 / fps},
                        {"executed_mmac_per_frame", macs / 1e6},
                        {"gmac_per_s", macs * fps / 1e9},
                        {"kept_bytes_per_frame", t.kept_bytes_per_frame}};
  std::cout << out.dump(2) << std::endl;
  return 0;
}

CommandRunner SetupBenchTrain(CLI::App& app) {
  struct Options {
    std::string method = "all";
    int batch = 32;
    int frames = 512;
    int threads = 2;
    int epochs = 2;
    std::string model;
    std::string batch_norm = "running";
    std::string precision = "fp32";
  };
  auto opt = std::make_shared<Options>();
  app.add_option("--method", opt->method, "Fine-tuning method: all, bn, fc, bias, bias_fc")->capture_default_str();
  app.add_option("--batch", opt->batch, "Batch size")->capture_default_str()->check(IntegerIn(1, 65536));
  app.add_option("--frames", opt->frames, "Frames per epoch")->capture_default_str()->check(IntegerIn(1, 100000000));
  AddThreadsOption(app, opt->threads);
  app.add_option("--epochs", opt->epochs, "Timed epochs (after one warm-up epoch)")
      ->capture_default_str()->check(IntegerIn(1, 100000));
  app.add_option("--model", opt->model, "ONNX model (default: freshly initialised Frontnet)");
  app.add_option("--bn", opt->batch_norm, "Batch norm during training: running or batch")
      ->capture_default_str()->check(CLI::IsMember({"running", "batch"}));
  app.add_option("--precision", opt->precision, "fp32, or int8: the integer trainer of quant/ (same JSON keys)")
      ->capture_default_str()->check(CLI::IsMember({"fp32", "int8"}));
  return [opt]() {
    const nn::FineTuneMode mode = nn::ParseFineTuneMode(opt->method);
    if (opt->precision == "int8") return BenchTrainInt8(*opt, mode);
    nn::Network network(LoadOrInit(opt->model));
    // An epoch's item order holds 8 bytes per frame; a batch keeps its activations.
    RequireMemory(8.0 * opt->frames + std::min(opt->batch, opt->frames) * InferenceBytesPerFrame(network.spec()) * 3.0,
                  "bench train --frames " + std::to_string(opt->frames) + " --batch " + std::to_string(opt->batch));
    network.ConfigureTraining({.mode = mode,
                               .batch_norm = opt->batch_norm == "batch" ? nn::BatchNormMode::kBatchStatistics
                                                                         : nn::BatchNormMode::kRunningStatistics,
                               .dropout = true,
                               .dropout_seed = 1});
    RandomFramesObjective objective(network.spec().input, opt->frames);
    train::TrainerOptions options;
    options.epochs = 1;
    options.batch_size = opt->batch;
    options.seed = 1;
    options.threads = opt->threads;
    options.progress = false;
    train::Train(network, objective, options);  // warm-up: allocations, caches
    options.epochs = opt->epochs;
    const train::TrainResult result = train::Train(network, objective, options);
    const double fps = result.frames / result.seconds;
    const int64_t macs = ExecutedTrainingMacs(network.spec(), mode);
    nlohmann::json out = {{"benchmark", "train"},
                          {"isa", std::string(IsaName(ActiveIsa()))},
                          {"method", opt->method},
                          {"batch", opt->batch},
                          {"frames", opt->frames},
                          {"epochs", opt->epochs},
                          {"threads", opt->threads},
                          {"batch_norm", opt->batch_norm},
                          {"frames_per_s", fps},
                          {"ms_per_frame", 1e3 / fps},
                          {"executed_mmac_per_frame", macs / 1e6},
                          {"gmac_per_s", macs * fps / 1e9},
                          {"kept_bytes_per_frame", result.kept_bytes_per_frame}};
    std::cout << DumpJson(out) << std::endl;
    return 0;
  };
}

CommandRunner SetupBenchInfer(CLI::App& app) {
  struct Options {
    int batch = 1;
    int threads = 1;
    double seconds = 3.0;
    std::string model;
  };
  auto opt = std::make_shared<Options>();
  app.add_option("--batch", opt->batch, "Batch size")->capture_default_str()->check(IntegerIn(1, 65536));
  AddThreadsOption(app, opt->threads);
  app.add_option("--seconds", opt->seconds, "Measuring time")->capture_default_str()->check(PositiveAtMost(3600));
  app.add_option("--model", opt->model, "ONNX model (default: freshly initialised Frontnet)");
  return [opt]() {
    nn::Network network(LoadOrInit(opt->model));
    network.set_threads(opt->threads);
    RequireMemory(opt->batch * InferenceBytesPerFrame(network.spec()), "bench infer --batch " + std::to_string(opt->batch));
    const nn::FeatureShape in = network.spec().input;
    nn::Tensor images(nn::Shape{opt->batch, in.c, in.h, in.w});
    std::mt19937_64 rng(5);
    for (int64_t i = 0; i < images.size(); ++i) images[i] = static_cast<float>(rng() % 256);
    for (int i = 0; i < 20; ++i) network.Predict(images);  // warm-up
    int64_t runs = 0;
    const auto start = Clock::now();
    double elapsed = 0.0;
    while (elapsed < opt->seconds) {
      network.Predict(images);
      ++runs;
      elapsed = std::chrono::duration<double>(Clock::now() - start).count();
    }
    const double fps = runs * opt->batch / elapsed;
    nlohmann::json out = {{"benchmark", "infer"},
                          {"isa", std::string(IsaName(ActiveIsa()))},
                          {"batch", opt->batch},
                          {"threads", opt->threads},
                          {"runs", runs},
                          {"frames_per_s", fps},
                          {"ms_per_frame", 1e3 / fps},
                          {"gmac_per_s", network.spec().ForwardMacs() * fps / 1e9}};
    std::cout << DumpJson(out) << std::endl;
    return 0;
  };
}

NANOTUNE_REGISTER_BENCH("train", "Training throughput of the float trainer (JSON)", SetupBenchTrain);
NANOTUNE_REGISTER_BENCH("infer", "Inference latency/throughput of the float network (JSON)", SetupBenchInfer);

}  // namespace
}  // namespace nanotune::apps
