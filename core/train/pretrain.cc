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
#include "core/train/checkpoint.h"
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

PretrainEpoch EpochFromJson(const nlohmann::json& j) {
  PretrainEpoch e{j.at("epoch").get<int>(),       j.at("loss").get<double>(),    j.at("lr").get<double>(),
                  j.at("seconds").get<double>(),  j.at("val_mae").get<double>(), j.at("val_r2").get<double>()};
  for (int k = 0; k < 4; ++k) {
    const nlohmann::json& output = j.at("val_outputs").at(data::kOutputNames[k]);
    e.val_mae_per_output[k] = output.at("mae").get<double>();
    e.val_r2_per_output[k] = output.at("r2").get<double>();
  }
  return e;
}

// What a resumed run must share with the checkpoint's (everything the bits depend on
// but the thread and rank counts).
nlohmann::json RunSettings(const PretrainOptions& options, size_t train_frames, size_t val_frames) {
  return {{"epochs", options.epochs},
          {"batch", options.batch_size},
          {"lr", options.lr},
          {"schedule", options.schedule == LrSchedule::kCosine ? "cosine" : "constant"},
          {"min_lr_fraction", options.min_lr_fraction},
          {"seed", options.seed},
          {"augment", options.augment},
          {"shards", options.shards},
          {"train_frames", train_frames},
          {"val_frames", val_frames}};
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

std::string CheckpointPath(const std::string& model_path) { return model_path + ".ckpt"; }

void CheckPretrainOutput(const PretrainOutput& output) {
  if (output.model_path.empty()) throw std::invalid_argument("pretraining needs an output model path");
  const std::string checkpoint = CheckpointPath(output.model_path);
  if (output.resume && !fs::exists(checkpoint)) {
    throw std::invalid_argument("--resume: " + checkpoint + " does not exist (nothing to resume)");
  }
  if (!output.resume && !output.overwrite && fs::exists(checkpoint)) {
    throw std::invalid_argument(checkpoint + " exists: pass --resume to continue that run, or --force to start afresh");
  }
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

namespace {

// Where a resumed run continues: the checkpoint's network, optimizer state and
// bookkeeping (every rank reads rank 0's bytes, so only rank 0 needs the file).
struct ResumePoint {
  TrainerOptions::Resume trainer;
  std::vector<PretrainEpoch> history;
  int best_epoch = 0;
  double best_val_mae = std::numeric_limits<double>::infinity();
  double train_seconds = 0.0;
};

ResumePoint LoadResumePoint(nn::Network& network, const PretrainOptions& options, const nlohmann::json& run,
                            int64_t items, const std::string& path, bool root) {
  std::string bytes = root ? ReadCheckpointBytes(path) : std::string();
  if (options.world != nullptr) options.world->Broadcast(bytes);
  TrainingCheckpoint checkpoint = DecodeCheckpoint(bytes, network.model(), path);
  CheckSameRun(checkpoint.run, run, path);
  if (checkpoint.epochs_done < options.epochs &&
      checkpoint.next_order != EpochOrder(items, options.seed, checkpoint.epochs_done + 1, true)) {
    throw std::invalid_argument("cannot resume from " + path + ": its data order for epoch " +
                                std::to_string(checkpoint.epochs_done + 1) +
                                " is not this training set's (another --train flight?)");
  }
  ResumePoint point;
  point.trainer = {checkpoint.epochs_done, checkpoint.steps_done, std::move(checkpoint.adam)};
  const nlohmann::json& book = checkpoint.bookkeeping;
  for (const nlohmann::json& e : book.at("history")) point.history.push_back(EpochFromJson(e));
  point.best_epoch = book.at("best_epoch").get<int>();
  if (point.best_epoch > 0) point.best_val_mae = book.at("best_val_mae").get<double>();
  point.train_seconds = book.at("train_seconds").get<double>();
  const nn::TrainingConfig config = network.training_config();
  network = nn::Network(std::move(checkpoint.model));
  network.ConfigureTraining(config);
  return point;
}

}  // namespace

PretrainResult Pretrain(nn::Network& network, const data::Flight& train, std::span<const int> train_frames,
                        const data::Flight& val, std::span<const int> val_frames, const PretrainOptions& options,
                        const PretrainOutput& output) {
  if (train_frames.empty() || val_frames.empty()) throw std::invalid_argument("pretraining needs labelled flights");
  if (options.epochs < 1) throw std::invalid_argument("epochs must be >= 1, got " + std::to_string(options.epochs));
  if (!(options.lr > 0)) throw std::invalid_argument("learning rate must be positive");
  const bool root = options.world == nullptr || options.world->rank() == 0;
  if (root) CheckPretrainOutput(output);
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
  trainer.progress = options.progress && root;
  trainer.label = "pretrain";
  trainer.shards = options.shards;
  trainer.world = options.world;

  const std::string partial = PartialPath(output.model_path);
  const std::string checkpoint_path = CheckpointPath(output.model_path);
  const nlohmann::json run = RunSettings(options, train_frames.size(), val_frames.size());
  PretrainObjective objective(train, train_frames, options);
  PretrainResult result;
  result.best_val_mae = std::numeric_limits<double>::infinity();
  double train_seconds = 0.0;
  ResumePoint resume;
  if (output.resume) {
    resume = LoadResumePoint(network, options, run, objective.items(), checkpoint_path, root);
    result.history = resume.history;
    result.best_epoch = resume.best_epoch;
    result.best_val_mae = resume.best_val_mae;
    train_seconds = resume.train_seconds;
    trainer.resume = &resume.trainer;
    if (root && result.best_epoch > 0 && !fs::exists(partial)) {
      throw std::runtime_error("cannot resume: " + partial + ", the best epoch's model, is missing");
    }
  }
  double exchange_seconds = 0.0, wait_seconds = 0.0;
  int64_t steps = 0;
  const auto start = Clock::now();
  auto record = [&](bool complete) {
    nlohmann::json history = nlohmann::json::array();
    for (const PretrainEpoch& e : result.history) history.push_back(EpochJson(e));
    nlohmann::json r = output.record_extra;
    r.update(run);
    r.update({{"complete", complete},
              {"epochs_done", result.history.size()},
              {"ranks", options.world != nullptr ? options.world->size() : 1},
              {"resumed_after_epoch", resume.trainer.epochs_done},
              {"best_epoch", result.best_epoch},
              {"best_val_mae", result.best_val_mae},
              {"seconds", std::chrono::duration<double>(Clock::now() - start).count()},
              {"train_frames_per_second", train_seconds > 0 ? result.history.size() * train_frames.size() / train_seconds : 0.0},
              {"exchange_seconds_per_step", steps > 0 ? exchange_seconds / steps : 0.0},
              {"wait_seconds_per_step", steps > 0 ? wait_seconds / steps : 0.0},
              {"history", history}});
    return r.dump(2) + "\n";
  };
  bool stopped = false;
  auto on_epoch = [&](const EpochReport& report) {
    train_seconds += report.seconds;
    if (root) {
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
      nlohmann::json history = nlohmann::json::array();
      for (const PretrainEpoch& h : result.history) history.push_back(EpochJson(h));
      TrainingCheckpoint checkpoint{run, report.epoch, report.steps_done,
                                    report.epoch < options.epochs
                                        ? EpochOrder(objective.items(), options.seed, report.epoch + 1, true)
                                        : std::vector<int64_t>{},
                                    {{"history", history},
                                     {"best_epoch", result.best_epoch},
                                     {"best_val_mae", result.best_val_mae},
                                     {"train_seconds", train_seconds}},
                                    network.model(),
                                    dynamic_cast<const Adam&>(*report.optimizer).moments()};
      WriteCheckpoint(checkpoint_path, checkpoint);
    }
    stopped = options.stop_after_epochs > 0 && report.epoch >= options.stop_after_epochs &&
              report.epoch < options.epochs;
    return !stopped;
  };
  const TrainResult trained = Train(network, objective, trainer, on_epoch);
  exchange_seconds = trained.exchange_seconds;
  wait_seconds = trained.wait_seconds;
  steps = trained.steps;
  result.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  result.train_frames_per_second = train_seconds > 0 ? result.history.size() * train_frames.size() / train_seconds : 0;
  result.exchange_seconds_per_step = steps > 0 ? exchange_seconds / steps : 0.0;
  result.wait_seconds_per_step = steps > 0 ? wait_seconds / steps : 0.0;
  if (stopped || !root) return result;

  // Complete: the best checkpoint becomes OUT, then the record says so.
  const nn::Model best = nn::ImportOnnx(partial);
  network = nn::Network(best);
  fs::rename(partial, output.model_path);
  WriteFileAtomically(output.model_path + ".json", record(true), output.overwrite ? Overwrite::kYes : Overwrite::kNo);
  std::error_code ignored;
  fs::remove(partial + ".json", ignored);
  fs::remove(checkpoint_path, ignored);
  result.complete = true;
  return result;
}

}  // namespace nanotune::train
