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
  Require(std::isfinite(o.carry_error_s) && o.carry_error_s >= 0.0,
          "the horizon of carried errors must be a finite number >= 0 s", o.carry_error_s);
}

namespace {

std::string PlainSeconds(double seconds) {
  char text[32];
  std::snprintf(text, sizeof text, "%g", seconds);
  return text;
}

// `count` of `pool` (still frames, or pairs of them, as `noun` says) drawn with
// `seed`, or all of them when there are fewer and the options allow it (with a note).
std::vector<int> StillSubset(std::span<const int> pool, int count, uint64_t seed, const std::string& noun,
                             const std::string& what, const FineTuneOptions& options, FineTuneItems* items) {
  if (options.fit_still_counts && static_cast<int>(pool.size()) < count) {
    if (pool.empty()) {
      throw std::invalid_argument("no " + noun + " in the fine-tune set for " + what +
                                  ": the label setup needs the subject standing still (motion capture shows when); "
                                  "use labels 'ideal' with motion capture");
    }
    items->notes.push_back("used the " + std::to_string(pool.size()) + " " + noun + " there are for " + what +
                           " (the setup asks for " + std::to_string(count) + ")");
    return {pool.begin(), pool.end()};
  }
  return data::RandomSubset(pool, count, seed, noun + " in the fine-tune set (for " + what + ")");
}

// `frames`, or with `whole_runs` every frame of `pool` in a still run that holds one
// of them: a pose known at a run's first frame is known, through the odometry, at
// every frame of the run (eq. 2), not only at the drawn ones.
std::vector<int> WholeRunsIf(bool whole_runs, const data::Flight& flight, const std::vector<int>& frames,
                             std::span<const int> pool, const data::StillOptions& still) {
  if (!whole_runs) return frames;
  std::vector<data::FrameRun> anchored;
  for (const data::FrameRun& run : data::SubjectStillRuns(flight, still)) {
    if (std::any_of(frames.begin(), frames.end(), [&](int f) { return f >= run.begin && f < run.end; })) {
      anchored.push_back(run);
    }
  }
  std::vector<int> out;
  for (const int frame : pool) {
    if (std::any_of(anchored.begin(), anchored.end(),
                    [&](const data::FrameRun& r) { return frame >= r.begin && frame < r.end; })) {
      out.push_back(frame);
    }
  }
  return out;
}

// Pairs made by `make(dt)` at options.dt_s, or with choose_dt at the longest of dt,
// dt/2, ... (down to kMinAutoDt_s) that gives any: the default dt where it fits, and
// where it does not, the closest to it (a longer dt sees more drone motion, so each
// pair says more). `make` throws std::invalid_argument when it finds none.
template <typename MakePairs>
std::vector<data::FrameIndexPair> PairsForOptions(const MakePairs& make, const FineTuneOptions& options,
                                                  FineTuneItems* items) {
  items->dt_s = options.dt_s;
  if (!options.choose_dt) return make(options.dt_s);
  std::string first_error;
  for (double dt = options.dt_s; dt >= kMinAutoDt_s - 1e-9; dt /= 2) {
    try {
      std::vector<data::FrameIndexPair> pairs = make(dt);
      if (dt != options.dt_s) {
        items->notes.push_back("state-consistency dt " + PlainSeconds(dt) + " s: none at dt " +
                               PlainSeconds(options.dt_s) + " s in this set (" + first_error + ")");
      }
      items->dt_s = dt;
      return pairs;
    } catch (const std::invalid_argument& e) {
      if (first_error.empty()) first_error = e.what();
    }
  }
  throw std::invalid_argument("no state-consistency pair at any dt from " + PlainSeconds(options.dt_s) +
                              " s down to " + PlainSeconds(kMinAutoDt_s) + " s: " + first_error);
}

}  // namespace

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
  // The operator's holds are where the t32 labels come from when the set has any (the
  // paper's cooperative scenario); else motion capture's still runs stand in for them.
  const std::vector<int> held =
      spec.task_still_count > 0 ? data::HeldFrames(flight, finetune_frames) : std::vector<int>{};
  const bool subject_known = std::all_of(finetune_frames.begin(), finetune_frames.end(),
                                         [&](int f) { return flight.samples[f].subject_truth.has_value(); });
  std::vector<int> still;
  std::vector<data::FrameRun> still_runs;
  if (spec.task_still_count > 0 || spec.sc_still_count > 0) {
    if (subject_known) {
      still = data::SubjectStillFrames(flight, finetune_frames, options.still);
      still_runs = data::SubjectStillRuns(flight, options.still);
    } else {  // CheckFlightSupports let it through: the holds are the known still frames
      still = held;
      for (const data::HeldRun& run : data::HeldRuns(flight)) still_runs.push_back(run.run);
    }
  }
  if (spec.task_still_count > 0) {
    const std::string what = "t(s" + std::to_string(spec.task_still_count) + ")";
    if (!held.empty()) {
      const std::vector<int> subset = StillSubset(held, spec.task_still_count, data::SeededRandom::DeriveSeed(options.seed, 1),
                                                  "held frames", what, options, &items);
      items.task = data::HoldTargets(flight, options.task_whole_runs ? held : subset);
      items.notes.push_back(what + ": labels from the operator's hold (" + std::to_string(items.task.size()) +
                            " of " + std::to_string(held.size()) + " held frames)");
    } else {
      const std::vector<int> subset = StillSubset(still, spec.task_still_count,
                                                  data::SeededRandom::DeriveSeed(options.seed, 1),
                                                  "subject-still frames", what, options, &items);
      items.task = data::PropagatedStillTargets(flight, WholeRunsIf(options.task_whole_runs, flight, subset,
                                                                    finetune_frames, options.still),
                                                options.still);
    }
  }
  if (spec.state_consistency && spec.sc_still_count > 0) {
    // sc(s128): pairs from 128 random still frames whose second frame lies in the same
    // still run as the first, so that the subject is still over the whole pair as the
    // loss assumes (a pair that only starts still ends, 2 s later, on a subject who may
    // have walked or turned away). A first frame with no such partner gives no pair.
    const std::vector<int> firsts =
        StillSubset(still, spec.sc_still_count, data::SeededRandom::DeriveSeed(options.seed, 2),
                    "subject-still frames", "sc(s" + std::to_string(spec.sc_still_count) + ")", options, &items);
    const auto make = [&](double dt) {
      if (!options.still_pairs_within_runs) return data::PairsAtDelta(flight, firsts, finetune_frames, dt);
      std::vector<data::FrameIndexPair> pairs = data::PairsWithinRuns(flight, firsts, finetune_frames, still_runs, dt);
      if (pairs.empty()) {
        throw std::invalid_argument("no pair of frames " + PlainSeconds(dt) + " s apart in one still run among " +
                                    std::to_string(firsts.size()) + " still frames");
      }
      return pairs;
    };
    items.pairs = data::PosePairsFromFlight(flight, PairsForOptions(make, options, &items), spec.drone_motion,
                                            spec.subject_motion);
  } else if (spec.state_consistency) {
    const auto make = [&](double dt) { return data::PairsAtDelta(flight, finetune_frames, finetune_frames, dt); };
    const std::vector<data::FrameIndexPair> pairs = PairsForOptions(make, options, &items);
    items.pairs = data::PosePairsFromFlight(flight, pairs, spec.drone_motion, spec.subject_motion);
  }
  return items;
}

std::vector<data::NearestTarget> PlanCarriedErrors(const data::Flight& flight, std::span<const int> frames,
                                                   const FineTuneOptions& options, FineTuneItems* items) {
  if (options.carry_error_s <= 0 || data::Spec(options.labels).task_all || items->task.empty()) return {};
  std::vector<data::NearestTarget> nearest =
      data::NearestTargetsWithin(flight, frames, items->task, options.carry_error_s);
  items->notes.push_back("carried the start model's errors at the task frames to the " +
                         std::to_string(nearest.size()) + " frames at most " + PlainSeconds(options.carry_error_s) +
                         " s from one");
  return nearest;
}

std::vector<geometry::TaskTarget> CarriedErrorTargets(std::span<const int> frames,
                                                      std::span<const geometry::Pose4d> start,
                                                      std::span<const geometry::TaskTarget> targets,
                                                      std::span<const data::NearestTarget> nearest) {
  if (start.size() != frames.size()) {
    throw std::invalid_argument("carried errors: " + std::to_string(start.size()) + " start predictions for " +
                                std::to_string(frames.size()) + " frames");
  }
  std::vector<geometry::TaskTarget> carried;
  carried.reserve(nearest.size());
  for (const data::NearestTarget& n : nearest) {
    const geometry::Pose4d& at = start[n.frame];
    const geometry::Pose4d& source = start[n.source];
    const geometry::Pose4d& target = targets[n.target].target;
    carried.push_back({frames[n.frame],
                       {at.x + (target.x - source.x), at.y + (target.y - source.y), at.z + (target.z - source.z),
                        geometry::WrapAngle(at.phi + geometry::WrapAngle(target.phi - source.phi))}});
  }
  return carried;
}

FineTuneReport FineTune(nn::Network& network, const data::Flight& flight, std::span<const int> finetune_frames,
                        const FineTuneOptions& options) {
  FineTuneItems items = BuildFineTuneItems(flight, finetune_frames, options);
  if (const std::vector<data::NearestTarget> nearest = PlanCarriedErrors(flight, finetune_frames, options, &items);
      !nearest.empty()) {
    const std::vector<geometry::TaskTarget> carried =
        CarriedErrorTargets(finetune_frames, PredictFrames(network, flight, finetune_frames), items.task, nearest);
    items.task.insert(items.task.end(), carried.begin(), carried.end());
  }
  FineTuneReport report;
  report.task_items = static_cast<int>(items.task.size());
  report.pairs = static_cast<int>(items.pairs.size());
  report.dt_s = items.pairs.empty() ? 0.0 : items.dt_s;
  report.notes = items.notes;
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
