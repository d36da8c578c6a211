#pragma once
// Self-supervised (or ideal) fine-tuning of a network on frames of one flight: the
// paper's label setups (core/data/label_setup.h) turned into training items, with
// augmentation, and the evaluation of a network on flight frames.

#include <cstdint>
#include <span>
#include <vector>

#include "core/data/augmentation.h"
#include "core/data/flight.h"
#include "core/data/label_setup.h"
#include "core/data/metrics.h"
#include "core/nn/network.h"
#include "core/train/trainer.h"

namespace nanotune::train {

struct FineTuneOptions {
  nn::FineTuneMode method = nn::FineTuneMode::kAll;
  data::LabelSetup labels = data::LabelSetup::kIdeal;
  double dt_s = 2.0;        // state-consistency time delta (the paper's best)
  double lambda_sc = 1.0;   // L = L_task + lambda_sc * L_sc
  int epochs = 5;
  int batch_size = 32;      // items per batch (a pair item puts two frames in the batch)
  double lr = 1e-3;         // of the optimizer
  OptimizerKind optimizer = OptimizerKind::kAdam;
  double beta1 = 0.9, beta2 = 0.999, eps = 1e-8;  // Adam (PyTorch's defaults)
  double momentum = 0.0;                          // SGD
  bool augment = true;      // photometric, flip, time reversal of pairs
  data::AugmentationOptions augmentation;
  bool shuffle = true;
  bool dropout = true;
  nn::BatchNormMode batch_norm = nn::BatchNormMode::kRunningStatistics;
  uint64_t seed = 0;        // subsets, shuffling, augmentation, dropout
  int threads = 2;
  bool progress = true;
  std::string label = "finetune";  // progress-line prefix
  // After each epoch (a progress bar, a job's status); returning false stops the run
  // there (a cancelled job: the network then holds the epochs done so far).
  EpochCallback on_epoch;
};

struct FineTuneReport {
  TrainResult training;
  int task_items = 0;  // frames with a task-loss target
  int pairs = 0;       // state-consistency pairs
};

// Throws std::invalid_argument naming the option when a number is not finite or out of
// its range (lambda_sc >= 0, lr > 0, dt > 0, betas in [0, 1), eps > 0, epochs and batch
// >= 1). BuildFineTuneItems and FineTune call it first.
void CheckFineTuneOptions(const FineTuneOptions& options);

// What a label setup makes of the fine-tune frames: task targets (flight index and
// target pose) and state-consistency pairs (flight indices, motions). Throws
// std::invalid_argument before any work when the request is impossible (missing
// channels, too few still frames, no pair at dt), saying what would be possible.
struct FineTuneItems {
  std::vector<geometry::TaskTarget> task;   // TaskTarget::frame = flight index
  std::vector<geometry::PosePair> pairs;    // PosePair::i/j = flight indices
};
FineTuneItems BuildFineTuneItems(const data::Flight& flight, std::span<const int> finetune_frames,
                                 const FineTuneOptions& options);

// The frames and loss terms of one batch of fine-tune items (item k < task.size() is
// task target k, the rest are pairs), augmented from `seed` as the float trainer does
// it: the integer trainer (quant/) builds its batches with this so that both paths
// see the same frames in the same order with the same augmentation.
struct FineTuneBatch {
  std::vector<cv::Mat> frames;                  // network inputs, in batch order
  std::vector<geometry::TaskTarget> task;       // TaskTarget::frame = index into frames
  std::vector<geometry::PosePair> pairs;        // PosePair::i/j = indices into frames
};
void MakeFineTuneBatch(const data::Flight& flight, const FineTuneItems& items, std::span<const int64_t> batch,
                       uint64_t seed, bool augment, const data::AugmentationOptions& augmentation,
                       FineTuneBatch* out);

// Fine-tunes `network` in place.
FineTuneReport FineTune(nn::Network& network, const data::Flight& flight,
                        std::span<const int> finetune_frames, const FineTuneOptions& options);

// Supervised training on every labelled frame of `flight` (pretraining): task loss
// with ground-truth labels, the network configured by the caller.
TrainResult TrainSupervised(nn::Network& network, const data::Flight& flight, std::span<const int> frames,
                            const TrainerOptions& options, bool augment,
                            const data::AugmentationOptions& augmentation = {},
                            const EpochCallback& on_epoch = {});

// Predictions for frames (inference path, `batch_size` at a time), in the order given.
std::vector<geometry::Pose4d> PredictImages(nn::Network& network, std::span<const cv::Mat> frames,
                                            int batch_size = 64);
// Index of the first prediction holding a NaN or an infinity, or -1.
int FirstNonFinitePose(std::span<const geometry::Pose4d> poses);

// Predictions for flight frames (inference path), in the order given.
std::vector<geometry::Pose4d> PredictFrames(nn::Network& network, const data::Flight& flight,
                                            std::span<const int> frames, int batch_size = 64);

// MAE and R^2 of the network on labelled flight frames, and whether its predictions
// collapsed towards a constant (the degeneration guard). Throws std::runtime_error
// naming the frame when a prediction is not finite: a NaN MAE is never an answer.
struct Evaluation {
  data::RegressionMetrics metrics;
  data::DegenerationVerdict degeneration;
};
Evaluation EvaluateModel(nn::Network& network, const data::Flight& flight, std::span<const int> frames);
// The metrics part of EvaluateModel.
data::RegressionMetrics Evaluate(nn::Network& network, const data::Flight& flight, std::span<const int> frames);

// All frame indices 0..flight.samples.size()-1 that have a label.
std::vector<int> LabelledFrames(const data::Flight& flight);

}  // namespace nanotune::train
