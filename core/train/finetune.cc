#include "core/train/finetune.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>

#include "core/data/acquisition.h"
#include "core/data/frame_tensor.h"
#include "core/geometry/state_consistency.h"
#include "core/train/learning_rate.h"
#include "core/train/pose_loss.h"

namespace nanotune::train {
namespace {

// Items of an epoch: task frames first, then state-consistency pairs. A batch's loss
// is an unbiased estimate of L_task + lambda_sc * L_sc over the whole set: each term
// is the batch mean over its items, weighted by its share of the batch relative to
// its share of the set.
class FlightObjective : public Objective {
 public:
  FlightObjective(const data::Flight& flight, FineTuneItems items, double lambda_sc, bool augment,
                  const data::AugmentationOptions& augmentation)
      : flight_(flight), items_(std::move(items)), lambda_sc_(lambda_sc), augment_(augment),
        augmentation_(augmentation) {}

  int64_t items() const override { return static_cast<int64_t>(items_.task.size() + items_.pairs.size()); }

  void MakeBatch(std::span<const int64_t> batch, uint64_t seed, nn::Tensor* images) override {
    batch_items_ = static_cast<int>(batch.size());
    MakeFineTuneBatch(flight_, items_, batch, seed, augment_, augmentation_, &batch_);
    data::FramesToTensor(batch_.frames, images);
  }

  double Loss(const nn::Tensor& predictions, nn::Tensor* grad) override {
    const geometry::PoseRows p = ToPoseRows(predictions);
    const int rows = static_cast<int>(p.rows());
    const double share = static_cast<double>(items()) / batch_items_;
    double value = 0.0;
    geometry::PoseRows g = geometry::PoseRows::Zero(rows, 4);
    if (!batch_.task.empty()) {
      const geometry::LossAndGradient task = geometry::TaskLoss(p, batch_.task);
      const double w = share * batch_.task.size() / items_.task.size();
      value += w * task.value;
      g += w * task.gradient;
    }
    if (!batch_.pairs.empty()) {
      const geometry::LossAndGradient sc = geometry::StateConsistencyLoss(p, batch_.pairs);
      const double w = lambda_sc_ * share * batch_.pairs.size() / items_.pairs.size();
      value += w * sc.value;
      g += w * sc.gradient;
    }
    ToTensor(g, grad);
    return value;
  }

 private:
  const data::Flight& flight_;
  FineTuneItems items_;
  double lambda_sc_;
  bool augment_;
  data::AugmentationOptions augmentation_;
  int batch_items_ = 0;
  FineTuneBatch batch_;
};

TrainerOptions ToTrainerOptions(const FineTuneOptions& options) {
  TrainerOptions t;
  t.epochs = options.epochs;
  t.batch_size = options.batch_size;
  t.seed = options.seed;
  t.shuffle = options.shuffle;
  t.threads = options.threads;
  t.optimizer = options.optimizer;
  t.adam = {.lr = options.lr, .beta1 = options.beta1, .beta2 = options.beta2, .eps = options.eps};
  t.sgd = {.lr = options.lr, .momentum = options.momentum};
  t.progress = options.progress;
  t.label = options.label;
  return t;
}

void Require(bool ok, const std::string& what, double value) {
  if (!ok) throw std::invalid_argument(what + ", got " + std::to_string(value));
}

}  // namespace

void MakeFineTuneBatch(const data::Flight& flight, const FineTuneItems& items, std::span<const int64_t> batch,
                       uint64_t seed, bool augment, const data::AugmentationOptions& augmentation,
                       FineTuneBatch* out) {
  out->task.clear();
  out->pairs.clear();
  out->frames.clear();
  for (int64_t item : batch) {
    data::SeededRandom random(data::SeededRandom::DeriveSeed(seed, static_cast<uint64_t>(item)));
    if (item < static_cast<int64_t>(items.task.size())) {
      const geometry::TaskTarget& t = items.task[item];
      data::TrainingFrame frame{flight.samples[t.frame].image, t.target};
      if (augment) frame = data::Augment(frame, augmentation, random);
      out->task.push_back({static_cast<int>(out->frames.size()), *frame.label});
      out->frames.push_back(std::move(frame.image));
      continue;
    }
    const geometry::PosePair& p = items.pairs[item - items.task.size()];
    data::TrainingPair pair{{flight.samples[p.i].image, std::nullopt},
                            {flight.samples[p.j].image, std::nullopt},
                            p.odometry_ij,
                            p.subject_motion_ij};
    if (augment) pair = data::Augment(pair, augmentation, random);
    const int row = static_cast<int>(out->frames.size());
    out->pairs.push_back({row, row + 1, pair.odometry_ij, pair.subject_motion_ij});
    out->frames.push_back(std::move(pair.first.image));
    out->frames.push_back(std::move(pair.second.image));
  }
}

void CheckFineTuneOptions(const FineTuneOptions& o) {
  Require(std::isfinite(o.lambda_sc) && o.lambda_sc >= 0.0, "lambda_sc must be a finite number >= 0", o.lambda_sc);
  if (!IsValidLearningRate(o.lr)) {  // %g: std::to_string prints 1e-300 as 0.000000
    char text[64];
    std::snprintf(text, sizeof text, "%g", o.lr);
    throw std::invalid_argument(std::string("the learning rate must be ") + kLearningRateRule + ", got " + text);
  }
  Require(std::isfinite(o.dt_s) && o.dt_s > 0.0, "the state-consistency dt must be a finite number > 0 s", o.dt_s);
  Require(o.beta1 >= 0.0 && o.beta1 < 1.0, "Adam's beta1 must be in [0, 1)", o.beta1);
  Require(o.beta2 >= 0.0 && o.beta2 < 1.0, "Adam's beta2 must be in [0, 1)", o.beta2);
  Require(std::isfinite(o.eps) && o.eps > 0.0, "Adam's eps must be a finite number > 0", o.eps);
  Require(o.momentum >= 0.0 && o.momentum < 1.0, "SGD momentum must be in [0, 1)", o.momentum);
  Require(o.epochs >= 1, "epochs must be >= 1", o.epochs);
  Require(o.batch_size >= 1, "the batch size must be >= 1", o.batch_size);
}

FineTuneItems BuildFineTuneItems(const data::Flight& flight, std::span<const int> finetune_frames,
                                 const FineTuneOptions& options) {
  CheckFineTuneOptions(options);
  if (finetune_frames.empty()) throw std::invalid_argument("the fine-tune set is empty");
  const data::LabelSetupSpec& spec = data::Spec(options.labels);
  data::CheckFlightSupports(flight, finetune_frames, options.labels);
  FineTuneItems items;
  if (spec.task_all) {
    for (int frame : finetune_frames) items.task.push_back({frame, *flight.samples[frame].label});
  }
  std::vector<int> still;
  if (spec.task_still_count > 0 || spec.sc_still_count > 0) {
    still = data::SubjectStillFrames(flight, finetune_frames);
  }
  if (spec.task_still_count > 0) {
    const std::vector<int> subset = data::RandomSubset(
        still, spec.task_still_count, data::SeededRandom::DeriveSeed(options.seed, 1),
        "subject-still frames in the fine-tune set (for t(s" + std::to_string(spec.task_still_count) + "))");
    items.task = data::PropagatedStillTargets(flight, subset);
  }
  if (spec.state_consistency) {
    std::vector<int> firsts(finetune_frames.begin(), finetune_frames.end());
    if (spec.sc_still_count > 0) {
      firsts = data::RandomSubset(
          still, spec.sc_still_count, data::SeededRandom::DeriveSeed(options.seed, 2),
          "subject-still frames in the fine-tune set (for sc(s" + std::to_string(spec.sc_still_count) + "))");
    }
    const std::vector<data::FrameIndexPair> pairs = data::PairsAtDelta(flight, firsts, finetune_frames, options.dt_s);
    items.pairs = data::PosePairsFromFlight(flight, pairs, spec.drone_motion, spec.subject_motion);
  }
  return items;
}

FineTuneReport FineTune(nn::Network& network, const data::Flight& flight, std::span<const int> finetune_frames,
                        const FineTuneOptions& options) {
  FineTuneItems items = BuildFineTuneItems(flight, finetune_frames, options);
  FineTuneReport report;
  report.task_items = static_cast<int>(items.task.size());
  report.pairs = static_cast<int>(items.pairs.size());
  network.ConfigureTraining({.mode = options.method,
                             .batch_norm = options.batch_norm,
                             .dropout = options.dropout,
                             .dropout_seed = data::SeededRandom::DeriveSeed(options.seed, 3)});
  FlightObjective objective(flight, std::move(items), options.lambda_sc, options.augment, options.augmentation);
  report.training = Train(network, objective, ToTrainerOptions(options), options.on_epoch);
  return report;
}

TrainResult TrainSupervised(nn::Network& network, const data::Flight& flight, std::span<const int> frames,
                            const TrainerOptions& options, bool augment,
                            const data::AugmentationOptions& augmentation, const EpochCallback& on_epoch) {
  FineTuneItems items;
  for (int frame : frames) {
    if (!flight.samples.at(frame).label) {
      throw std::invalid_argument("frame " + std::to_string(frame) + " of " + flight.name + " has no label");
    }
    items.task.push_back({frame, *flight.samples[frame].label});
  }
  FlightObjective objective(flight, std::move(items), 1.0, augment, augmentation);
  return Train(network, objective, options, on_epoch);
}

std::vector<geometry::Pose4d> PredictImages(nn::Network& network, std::span<const cv::Mat> frames,
                                            int batch_size) {
  if (batch_size < 1) throw std::invalid_argument("the batch size must be >= 1, got " + std::to_string(batch_size));
  std::vector<geometry::Pose4d> poses;
  poses.reserve(frames.size());
  nn::Tensor images;
  for (size_t begin = 0; begin < frames.size(); begin += batch_size) {
    const size_t end = std::min(frames.size(), begin + batch_size);
    data::FramesToTensor(frames.subspan(begin, end - begin), &images);
    const nn::Tensor out = network.Predict(images);
    for (int n = 0; n < out.shape().n; ++n) {
      const float* p = out.sample(n);
      poses.push_back({p[0], p[1], p[2], p[3]});
    }
  }
  return poses;
}

int FirstNonFinitePose(std::span<const geometry::Pose4d> poses) {
  for (size_t k = 0; k < poses.size(); ++k) {
    const geometry::Pose4d& p = poses[k];
    if (!std::isfinite(p.x) || !std::isfinite(p.y) || !std::isfinite(p.z) || !std::isfinite(p.phi)) {
      return static_cast<int>(k);
    }
  }
  return -1;
}

std::vector<geometry::Pose4d> PredictFrames(nn::Network& network, const data::Flight& flight,
                                            std::span<const int> frames, int batch_size) {
  std::vector<cv::Mat> images;
  images.reserve(frames.size());
  for (int frame : frames) images.push_back(flight.samples.at(frame).image);
  return PredictImages(network, images, batch_size);
}

Evaluation EvaluateModel(nn::Network& network, const data::Flight& flight, std::span<const int> frames) {
  std::vector<geometry::Pose4d> labels;
  for (int frame : frames) {
    if (!flight.samples.at(frame).label) {
      throw std::invalid_argument("frame " + std::to_string(frame) + " of " + flight.name + " has no label");
    }
    labels.push_back(*flight.samples[frame].label);
  }
  const std::vector<geometry::Pose4d> predictions = PredictFrames(network, flight, frames);
  if (const int bad = FirstNonFinitePose(predictions); bad >= 0) {
    throw std::runtime_error("the model predicts a non-finite pose for frame " + std::to_string(frames[bad]) +
                             " of " + flight.name + ": it cannot be evaluated (diverged or corrupt model?)");
  }
  return {data::ComputeRegressionMetrics(predictions, labels), data::CheckDegeneration(predictions, labels)};
}

data::RegressionMetrics Evaluate(nn::Network& network, const data::Flight& flight, std::span<const int> frames) {
  return EvaluateModel(network, flight, frames).metrics;
}

std::vector<int> LabelledFrames(const data::Flight& flight) {
  std::vector<int> frames;
  for (int i = 0; i < static_cast<int>(flight.samples.size()); ++i) {
    if (flight.samples[i].label) frames.push_back(i);
  }
  return frames;
}

}  // namespace nanotune::train
