#pragma once
// Self-supervised (or ideal) fine-tuning of a network on frames of one flight: the
// paper's label setups (core/data/label_setup.h) turned into training items, with
// augmentation, and the evaluation of a network on flight frames.

#include <cstdint>
#include <span>
#include <string>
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
  // What the daemon and `nanotune finetune` set for a user's collection, where the
  // paper's protocol (the default, false) refuses: a setup that asks for more
  // subject-still frames than the set has uses the ones it has, and a dt that gives no
  // pair is halved (down to kMinAutoDt_s) until one does; each said in
  // FineTuneReport::notes.
  bool fit_still_counts = false;
  bool choose_dt = false;
  // Which frames count as subject-still (t(s32), sc(s128)).
  data::StillOptions still;
  // sc(s128): both frames of a pair in one still run (true), or, as the paper's
  // first reading, only the first (the second is then wherever dt lands).
  bool still_pairs_within_runs = true;
  // t(s32): the task loss on every fine-tune frame of the still runs that hold the 32
  // drawn frames (their targets are as well known), not on the 32 alone; with the
  // operator's holds, on every held frame. False is the paper's protocol (the
  // experiments); the daemon, `nanotune finetune` and the demo set it
  // (docs/results/self-supervision/, "Whole still runs").
  bool task_whole_runs = false;
  // Setups with task targets on some frames only (t32): every other frame whose nearest
  // target frame is at most this many seconds away also gets a target, the start
  // model's prediction corrected by its error at that target frame
  // (CarriedErrorTargets). 0, the paper's protocol (the experiments), carries none;
  // the daemon, `nanotune finetune` and the demo set kUserCarryError_s
  // (docs/results/self-supervision/, "Carried errors").
  double carry_error_s = 0.0;
  int threads = 2;
  bool progress = true;
  std::string label = "finetune";  // progress-line prefix
  // After each epoch (a progress bar, a job's status); returning false stops the run
  // there (a cancelled job: the network then holds the epochs done so far).
  EpochCallback on_epoch;
};

// The shortest state-consistency dt that FineTuneOptions::choose_dt goes down to.
inline constexpr double kMinAutoDt_s = 0.25;
// FineTuneOptions::carry_error_s for a user's collection: the paper's best
// state-consistency dt, the horizon over which its pairs take the view to change little.
inline constexpr double kUserCarryError_s = 2.0;

struct FineTuneReport {
  TrainResult training;
  int task_items = 0;  // frames with a task-loss target
  int pairs = 0;       // state-consistency pairs
  double dt_s = 0.0;   // the dt the pairs were made at (0: no state consistency)
  std::vector<std::string> notes;  // what was adapted to the data (FineTuneOptions::fit_still_counts, choose_dt)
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
  double dt_s = 0.0;                        // the pairs' dt
  std::vector<std::string> notes;           // see FineTuneReport::notes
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

// The targets data::NearestTargetsWithin finds for `frames`: frames[n.frame] gets
// start[n.frame] + (targets[n.target] - start[n.source]) (phi on the circle), where
// start[k] is the start model's prediction for frames[k].
std::vector<geometry::TaskTarget> CarriedErrorTargets(std::span<const int> frames,
                                                      std::span<const geometry::Pose4d> start,
                                                      std::span<const geometry::TaskTarget> targets,
                                                      std::span<const data::NearestTarget> nearest);

// The frames of `frames` whose targets are carried (data::NearestTargetsWithin at
// options.carry_error_s), with a note in items->notes; none when carry_error_s is 0,
// when the setup has a target on every frame, or when items has no task target. The
// float path (FineTune) and the integer one (quant::FineTuneInt) both start here.
std::vector<data::NearestTarget> PlanCarriedErrors(const data::Flight& flight, std::span<const int> frames,
                                                   const FineTuneOptions& options, FineTuneItems* items);

// Fine-tunes `network` in place; with options.carry_error_s, the start's errors are
// carried from its predictions before the first step (CarriedErrorTargets).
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
