#include "core/train/pretrain.h"

#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <filesystem>
#include <limits>
#include <stdexcept>

#include <omp.h>

#include "core/data/frame_tensor.h"
#include "core/nn/onnx_io.h"
#include "core/train/finetune.h"
#include "core/train/pose_loss.h"
#include "core/train/trainer.h"
#include "core/util/atomic_file.h"

namespace nanotune::train {
namespace {

namespace fs = std::filesystem;
using Clock = std::chrono::steady_clock;

// Supervised frames, augmented in parallel over the batch (each frame from its own
// seed, so the bits do not depend on the thread count): with two cores the batch is
// ready in half the time, and preparation stays a small part of a training step.
class PretrainObjective : public Objective {
 public:
  PretrainObjective(const data::Flight& flight, std::span<const int> frames, const PretrainOptions& options)
      : flight_(flight), frames_(frames.begin(), frames.end()), options_(options) {
    for (int frame : frames_) {
      if (!flight.samples.at(frame).label) {
        throw std::invalid_argument("frame " + std::to_string(frame) + " of " + flight.name + " has no label");
      }
    }
  }

  int64_t items() const override { return static_cast<int64_t>(frames_.size()); }

  void MakeBatch(std::span<const int64_t> batch, uint64_t seed, nn::Tensor* images) override {
    const int n = static_cast<int>(batch.size());
    rows_.resize(n);
    targets_.resize(n);
#pragma omp parallel for schedule(static) num_threads(options_.threads)
    for (int k = 0; k < n; ++k) {
      const data::Sample& sample = flight_.samples[frames_[batch[k]]];
      data::TrainingFrame frame{sample.image, *sample.label};
      if (options_.augment) {
        data::SeededRandom random(data::SeededRandom::DeriveSeed(seed, static_cast<uint64_t>(batch[k])));
        frame = data::Augment(frame, options_.augmentation, random);
      }
      rows_[k] = std::move(frame.image);
      targets_[k] = *frame.label;
    }
    data::FramesToTensor(rows_, images);
  }

  double Loss(const nn::Tensor& predictions, nn::Tensor* grad) override {
    return PoseL1Loss(predictions, targets_, grad);
  }

 private:
  const data::Flight& flight_;
  std::vector<int> frames_;
  const PretrainOptions& options_;
  std::vector<cv::Mat> rows_;
  std::vector<geometry::Pose4d> targets_;
};

std::string PartialPath(const std::string& path) { return path + ".partial"; }

nlohmann::json EpochJson(const PretrainEpoch& e) {
  nlohmann::json outputs = nlohmann::json::object();
  for (int k = 0; k < 4; ++k) {
    outputs[data::kOutputNames[k]] = {{"mae", e.val_mae_per_output[k]}, {"r2", e.val_r2_per_output[k]}};
  }
  return {{"epoch", e.epoch}, {"loss", e.loss},       {"lr", e.lr},          {"seconds", e.seconds},
          {"val_mae", e.val_mae}, {"val_r2", e.val_r2}, {"val_outputs", outputs}};
}

}  // namespace

data::AugmentationOptions PretrainAugmentation() {
  data::AugmentationOptions options;
  options.photometric_options.exposure_gain_min = 0.6;
  options.photometric_options.exposure_gain_max = 1.6;
  return options;
}

double PretrainLearningRate(const PretrainOptions& options, int epoch) {
  if (options.schedule == LrSchedule::kConstant || options.epochs <= 1) return options.lr;
  const double t = static_cast<double>(epoch - 1) / (options.epochs - 1);
  const double floor = options.lr * options.min_lr_fraction;
  return floor + 0.5 * (options.lr - floor) * (1.0 + std::cos(M_PI * t));
}

void CheckPretrainOutput(const PretrainOutput& output) {
  if (output.model_path.empty()) throw std::invalid_argument("pretraining needs an output model path");
  if (!output.overwrite) {
    for (const std::string& path : {output.model_path, output.model_path + ".json"}) {
      if (fs::exists(path)) throw std::invalid_argument(path + " exists; pass --force to overwrite it");
    }
  }
  // Opening (and dropping) a writer checks that the folder exists and is writable.
  AtomicFile probe(PartialPath(output.model_path) + ".json", Overwrite::kYes);
}

void CheckFiniteModel(const nn::Model& model, const std::string& what) {
  for (size_t l = 0; l < model.layers.size(); ++l) {
    const nn::LayerParameters& p = model.layers[l];
    const std::pair<const char*, const nn::Tensor*> tensors[] = {
        {"weight", &p.weight}, {"bias", &p.bias}, {"running_mean", &p.running_mean}, {"running_var", &p.running_var}};
    for (const auto& [name, tensor] : tensors) {
      for (int64_t i = 0; i < tensor->size(); ++i) {
        if (!std::isfinite((*tensor)[i])) {
          throw std::invalid_argument(what + ": layer '" + model.spec.layers[l].name + "' " + name + "[" +
                                      std::to_string(i) + "] is " + std::to_string((*tensor)[i]) +
                                      "; start from a model with finite weights (or a fresh initialisation)");
        }
      }
    }
  }
}

PretrainResult Pretrain(nn::Network& network, const data::Flight& train, std::span<const int> train_frames,
                        const data::Flight& val, std::span<const int> val_frames, const PretrainOptions& options,
                        const PretrainOutput& output) {
  if (train_frames.empty() || val_frames.empty()) throw std::invalid_argument("pretraining needs labelled flights");
  if (options.epochs < 1) throw std::invalid_argument("epochs must be >= 1, got " + std::to_string(options.epochs));
  if (!(options.lr > 0)) throw std::invalid_argument("learning rate must be positive");
  CheckPretrainOutput(output);
  CheckFiniteModel(network.model(), "the initial model");
  network.ConfigureTraining({.mode = nn::FineTuneMode::kAll,
                             .batch_norm = nn::BatchNormMode::kBatchStatistics,
                             .dropout = true,
                             .dropout_seed = options.seed + 1});
  TrainerOptions trainer;
  trainer.epochs = options.epochs;
  trainer.batch_size = options.batch_size;
  trainer.seed = options.seed;
  trainer.threads = options.threads;
  trainer.adam.lr = options.lr;
  trainer.lr_at_epoch = [&options](int epoch) { return PretrainLearningRate(options, epoch); };
  trainer.progress = options.progress;
  trainer.label = "pretrain";

  const std::string partial = PartialPath(output.model_path);
  PretrainResult result;
  result.best_val_mae = std::numeric_limits<double>::infinity();
  double train_seconds = 0.0;
  const auto start = Clock::now();
  auto record = [&](bool complete) {
    nlohmann::json history = nlohmann::json::array();
    for (const PretrainEpoch& e : result.history) history.push_back(EpochJson(e));
    nlohmann::json r = output.record_extra;
    r.update({{"complete", complete},
              {"train_frames", train_frames.size()},
              {"val_frames", val_frames.size()},
              {"epochs", options.epochs},
              {"epochs_done", result.history.size()},
              {"batch", options.batch_size},
              {"lr", options.lr},
              {"schedule", options.schedule == LrSchedule::kCosine ? "cosine" : "constant"},
              {"min_lr_fraction", options.min_lr_fraction},
              {"augment", options.augment},
              {"seed", options.seed},
              {"best_epoch", result.best_epoch},
              {"best_val_mae", result.best_val_mae},
              {"seconds", std::chrono::duration<double>(Clock::now() - start).count()},
              {"train_frames_per_second", train_seconds > 0 ? result.history.size() * train_frames.size() / train_seconds : 0.0},
              {"history", history}});
    return r.dump(2) + "\n";
  };
  PretrainObjective objective(train, train_frames, options);
  auto on_epoch = [&](const EpochReport& report) {
    train_seconds += report.seconds;
    const data::RegressionMetrics m = Evaluate(network, val, val_frames);
    PretrainEpoch e{report.epoch, report.loss, PretrainLearningRate(options, report.epoch), report.seconds,
                    m.mean_mae, m.mean_r2, m.mae, m.r2};
    result.history.push_back(e);
    const bool best = m.mean_mae < result.best_val_mae;
    if (options.progress) {
      std::fprintf(stderr, "  epoch %d: lr %.2e, train loss %.4f, validation MAE %.4f (x %.3f y %.3f z %.3f phi %.3f) R2 %.1f%%%s\n",
                   report.epoch, e.lr, report.loss, m.mean_mae, m.mae[0], m.mae[1], m.mae[2], m.mae[3],
                   100 * m.mean_r2, best ? "  (best)" : "");
    }
    if (best) {
      result.best_val_mae = m.mean_mae;
      result.best_epoch = report.epoch;
      nn::ExportOnnx(network.model(), partial);  // writes beside it and renames
    }
    WriteFileAtomically(partial + ".json", record(false), Overwrite::kYes);
    return true;
  };
  Train(network, objective, trainer, on_epoch);
  result.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  result.train_frames_per_second = train_seconds > 0 ? result.history.size() * train_frames.size() / train_seconds : 0;

  // Complete: the best checkpoint becomes OUT, then the record says so.
  const nn::Model best = nn::ImportOnnx(partial);
  network = nn::Network(best);
  fs::rename(partial, output.model_path);
  WriteFileAtomically(output.model_path + ".json", record(true), output.overwrite ? Overwrite::kYes : Overwrite::kNo);
  std::error_code ignored;
  fs::remove(partial + ".json", ignored);
  return result;
}

}  // namespace nanotune::train
