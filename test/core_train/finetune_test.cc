#include <algorithm>
#include <cmath>
#include <limits>

#include <gtest/gtest.h>

#include "core/geometry/state_consistency.h"

#include "core/data/acquisition.h"
#include "core/nn/network.h"
#include "core/train/finetune.h"
#include "test/common/synthetic_flight_util.h"

namespace nanotune::train {
namespace {

using data::LabelSetup;

TEST(FineTuneItemsTest, EachLabelSetupBuildsTheItemsThePaperDefines) {
  const data::Flight flight = SyntheticFlight(600);  // 150 s at 4 Hz, half of it still
  const std::vector<int> frames = FrameRange(0, 512);
  FineTuneOptions options;
  options.dt_s = 2.0;
  options.labels = LabelSetup::kIdeal;
  FineTuneItems ideal = BuildFineTuneItems(flight, frames, options);
  EXPECT_EQ(ideal.task.size(), 512u);
  EXPECT_TRUE(ideal.pairs.empty());

  options.labels = LabelSetup::kScNoisy;
  FineTuneItems noisy = BuildFineTuneItems(flight, frames, options);
  EXPECT_TRUE(noisy.task.empty());
  // Every frame with a partner 2 s (8 frames) later inside the set starts a pair.
  EXPECT_EQ(noisy.pairs.size(), 512u - 8u);
  for (const auto& p : noisy.pairs) EXPECT_EQ(p.j - p.i, 8);
  // Onboard odometry (drifting) between the two frames, subject motion from mocap.
  const auto& p0 = noisy.pairs[0];
  const geometry::Pose4d odo = flight.samples[p0.i].odometry.Between(flight.samples[p0.j].odometry);
  EXPECT_NEAR(p0.odometry_ij.x, odo.x, 1e-12);
  EXPECT_NEAR(p0.odometry_ij.phi, odo.phi, 1e-12);

  options.labels = LabelSetup::kT32Sc128;
  FineTuneItems t32 = BuildFineTuneItems(flight, frames, options);
  EXPECT_EQ(t32.task.size(), 32u);
  // 128 still first frames; a pair needs its second frame 2 s (8 frames) later in the
  // same 5 s still run (20 frames), which 12 of every 20 still frames have.
  EXPECT_LE(t32.pairs.size(), 128u);
  EXPECT_GT(t32.pairs.size(), 128u * 12 / 20 - 20);
  EXPECT_LT(t32.pairs.size(), 128u * 12 / 20 + 20);
  const std::vector<data::FrameRun> runs = data::SubjectStillRuns(flight);
  for (const auto& p : t32.pairs) {
    EXPECT_TRUE(std::any_of(runs.begin(), runs.end(), [&](const data::FrameRun& r) {
      return p.i >= r.begin && p.j < r.end;
    })) << "pair (" << p.i << ", " << p.j << ") leaves its still run";
  }
  for (const auto& p : t32.pairs) {
    EXPECT_EQ(p.subject_motion_ij.x, 0.0);  // assumed still
    EXPECT_EQ(p.subject_motion_ij.phi, 0.0);
  }
}

// With task_whole_runs (the CLI's and daemon's default) the task loss covers every
// fine-tune frame of each still run that one of the 32 drawn frames falls in, each
// target the run's first label carried by the odometry, and nothing outside those runs.
TEST(FineTuneItemsTest, WholeStillRunsTakeEveryFrameOfTheRunsTheDrawnFramesFallIn) {
  const data::Flight flight = SyntheticFlight(600);  // 5 s still runs (20 frames)
  const std::vector<int> frames = FrameRange(0, 512);
  FineTuneOptions options;
  options.labels = LabelSetup::kT32Sc128;
  const FineTuneItems drawn = BuildFineTuneItems(flight, frames, options);
  ASSERT_EQ(drawn.task.size(), 32u);
  options.task_whole_runs = true;
  const FineTuneItems whole = BuildFineTuneItems(flight, frames, options);

  std::vector<int> expected;  // the runs the 32 drawn frames fall in, clipped to the set
  for (const data::FrameRun& run : data::SubjectStillRuns(flight)) {
    const bool anchored = std::any_of(drawn.task.begin(), drawn.task.end(), [&](const geometry::TaskTarget& t) {
      return t.frame >= run.begin && t.frame < run.end;
    });
    for (int f = run.begin; anchored && f < run.end && f < 512; ++f) expected.push_back(f);
  }
  std::vector<int> got;
  for (const geometry::TaskTarget& t : whole.task) got.push_back(t.frame);
  std::sort(got.begin(), got.end());
  EXPECT_EQ(got, expected);
  EXPECT_GT(got.size(), 32u * 2);  // 32 draws from 20-frame runs hit far more than 32 frames
  for (const geometry::TaskTarget& t : whole.task) {
    const geometry::TaskTarget propagated = data::PropagatedStillTargets(flight, std::vector<int>{t.frame})[0];
    EXPECT_EQ(t.target.Vector(), propagated.target.Vector()) << "frame " << t.frame;
  }
  EXPECT_EQ(whole.pairs.size(), drawn.pairs.size());  // the pairs do not change
}

// The cooperative scenario without motion capture: the operator's hold gives the t32
// setups their labels (the stated pose carried by odometry, data::HoldTargets) and
// their still frames, and the answer says so. With motion capture as well, the labels
// are still the operator's: that is what a room without it would have.
TEST(FineTuneItemsTest, AHoldGivesTheT32LabelsWithoutMotionCapture) {
  data::Flight flight = SyntheticFlight(600);
  const int64_t begin = flight.samples[40].utime, end = flight.samples[79].utime;  // 40 frames, 10 s
  flight.holds.push_back({begin, end, geometry::Pose4d{1.5, 0.1, -0.05, 0.2}});
  const std::vector<int> frames = FrameRange(0, 512);
  const std::vector<int> held = FrameRange(40, 80);
  FineTuneOptions options;
  options.labels = LabelSetup::kT32Sc128;
  options.fit_still_counts = true;  // 40 held frames, not 128 (the CLI's and daemon's default)
  for (const bool mocap : {true, false}) {
    data::Flight f = flight;
    if (!mocap) {
      for (data::Sample& s : f.samples) s.drone_truth.reset(), s.subject_truth.reset(), s.label.reset();
    }
    const FineTuneItems items = BuildFineTuneItems(f, frames, options);
    ASSERT_EQ(items.task.size(), 32u) << "mocap " << mocap;
    for (const geometry::TaskTarget& t : items.task) {
      EXPECT_TRUE(t.frame >= 40 && t.frame < 80) << t.frame;
      const geometry::TaskTarget expected = data::HoldTargets(f, std::vector<int>{t.frame})[0];
      EXPECT_EQ(t.target.Vector(), expected.target.Vector());
    }
    EXPECT_TRUE(std::any_of(items.notes.begin(), items.notes.end(),
                            [](const std::string& n) { return n.find("operator's hold") != std::string::npos; }));
    if (!mocap) {  // the hold is the only stretch known still: every pair lies in it
      ASSERT_FALSE(items.pairs.empty());
      for (const auto& p : items.pairs) EXPECT_TRUE(p.i >= 40 && p.j < 80) << p.i << ", " << p.j;
    }
  }
  // Without the hold, a flight without motion capture has no t32 labels.
  for (data::Sample& s : flight.samples) s.drone_truth.reset(), s.subject_truth.reset(), s.label.reset();
  flight.holds.clear();
  EXPECT_THROW(BuildFineTuneItems(flight, frames, options), std::invalid_argument);
}

TEST(FineTuneItemsTest, ImpossibleRequestsFailBeforeAnyWork) {
  const data::Flight flight = SyntheticFlight(100);
  FineTuneOptions options;
  options.labels = LabelSetup::kScNoisy;
  options.dt_s = 60.0;  // longer than the 25 s set
  EXPECT_THROW(BuildFineTuneItems(flight, FrameRange(0, 100), options), std::invalid_argument);
  options.labels = LabelSetup::kT32Sc128;  // 128 still frames do not exist in 12 s
  options.dt_s = 1.0;
  EXPECT_THROW(BuildFineTuneItems(flight, FrameRange(0, 48), options), std::invalid_argument);
  options.labels = LabelSetup::kIdeal;
  EXPECT_THROW(BuildFineTuneItems(flight, {}, options), std::invalid_argument);
}

TEST(FineTuneTest, IdealFineTuningReducesTheErrorOnTheFineTuneSet) {
  const data::Flight flight = SyntheticFlight(128);
  const std::vector<int> frames = FrameRange(0, 128);
  nn::Network network(nn::InitModel(nn::FrontnetSpec(), 1));
  const double before = Evaluate(network, flight, frames).mean_mae;
  FineTuneOptions options;
  options.method = nn::FineTuneMode::kLastLayerOnly;
  options.epochs = 8;
  options.lr = 1e-2;
  options.progress = false;
  const FineTuneReport report = FineTune(network, flight, frames, options);
  EXPECT_EQ(report.task_items, 128);
  EXPECT_EQ(report.training.epochs.size(), 8u);
  EXPECT_LT(Evaluate(network, flight, frames).mean_mae, 0.7 * before);
}

TEST(FineTuneTest, StateConsistencyRunsOnPairsAndIsDeterministic) {
  const data::Flight flight = SyntheticFlight(200);
  const std::vector<int> frames = FrameRange(0, 160);
  FineTuneOptions options;
  options.method = nn::FineTuneMode::kBatchNormOnly;
  options.labels = LabelSetup::kScPerfect;
  options.epochs = 1;
  options.progress = false;
  options.seed = 5;
  nn::Network a(nn::InitModel(nn::FrontnetSpec(), 2)), b(nn::InitModel(nn::FrontnetSpec(), 2));
  options.threads = 1;
  const FineTuneReport ra = FineTune(a, flight, frames, options);
  options.threads = 2;
  const FineTuneReport rb = FineTune(b, flight, frames, options);
  EXPECT_GT(ra.pairs, 100);
  EXPECT_EQ(ra.training.frames, 2 * ra.pairs);  // both frames of every pair go through the network
  EXPECT_EQ(ra.training.epochs[0].loss, rb.training.epochs[0].loss);
  const auto pa = PredictFrames(a, flight, frames), pb = PredictFrames(b, flight, frames);
  for (size_t i = 0; i < pa.size(); ++i) ASSERT_EQ(pa[i].x, pb[i].x);
}

// The state-consistency loss of a network's predictions over the pairs of `items`.
double ScLoss(nn::Network& network, const data::Flight& flight, const FineTuneItems& items) {
  std::vector<int> frames;
  std::vector<geometry::PosePair> rows;
  for (const geometry::PosePair& p : items.pairs) {
    rows.push_back({static_cast<int>(frames.size()), static_cast<int>(frames.size()) + 1, p.odometry_ij,
                    p.subject_motion_ij});
    frames.push_back(p.i);
    frames.push_back(p.j);
  }
  const std::vector<geometry::Pose4d> poses = PredictFrames(network, flight, frames);
  return geometry::StateConsistencyLoss(geometry::ToRows(poses), rows).value;
}

FineTuneOptions DeterministicOptions() {
  FineTuneOptions options;
  options.augment = false;
  options.dropout = false;
  options.shuffle = false;
  options.progress = false;
  options.threads = 1;
  return options;
}

TEST(FineTuneTest, StateConsistencyFineTuningLowersTheStateConsistencyLoss) {
  const data::Flight flight = SyntheticFlight(160);
  const std::vector<int> frames = FrameRange(0, 160);
  FineTuneOptions options = DeterministicOptions();
  options.method = nn::FineTuneMode::kLastLayerOnly;
  options.labels = LabelSetup::kScPerfect;  // true drone and subject motion: only SC pairs
  options.epochs = 10;
  options.lr = 1e-3;
  nn::Network network(nn::InitModel(nn::FrontnetSpec(), 4));
  const FineTuneItems items = BuildFineTuneItems(flight, frames, options);
  ASSERT_TRUE(items.task.empty());
  ASSERT_GT(items.pairs.size(), 100u);
  const double before = ScLoss(network, flight, items);
  const FineTuneReport report = FineTune(network, flight, frames, options);
  const double after = ScLoss(network, flight, items);
  // Gradient descent on L_sc itself: the pairs' residual must fall, and the trainer's
  // reported epoch loss too.
  EXPECT_LT(after, 0.8 * before) << before << " -> " << after;
  EXPECT_LT(report.training.epochs.back().loss, report.training.epochs.front().loss);
}

// With plain SGD and the whole set in one batch, one step moves the parameters by
// -lr (g_task + lambda_sc g_sc): lambda 0 is the task gradient alone, lambda 2 adds
// twice the state-consistency part that lambda 1 adds.
TEST(FineTuneTest, LambdaScWeighsTheStateConsistencyGradient) {
  const data::Flight flight = SyntheticFlight(600);
  const std::vector<int> frames = FrameRange(0, 512);
  FineTuneOptions options = DeterministicOptions();
  options.method = nn::FineTuneMode::kLastLayerOnly;
  options.labels = LabelSetup::kT32Sc128;
  options.epochs = 1;
  options.batch_size = 1000;  // one batch: every task item and pair
  options.optimizer = OptimizerKind::kSgd;
  options.lr = 0.05;
  const nn::Model start = nn::InitModel(nn::FrontnetSpec(), 6);
  const int fc = start.spec.IndexOf("fc");
  auto step = [&](double lambda) {
    options.lambda_sc = lambda;
    nn::Network network(start);
    FineTune(network, flight, frames, options);
    std::vector<double> delta;
    const nn::Tensor& w = network.model().layers[fc].weight;
    for (int64_t k = 0; k < w.size(); ++k) delta.push_back(double{w[k]} - start.layers[fc].weight[k]);
    return delta;
  };
  const std::vector<double> d0 = step(0.0), d1 = step(1.0), d2 = step(2.0);
  double largest_sc = 0.0, largest_task = 0.0;
  for (size_t k = 0; k < d0.size(); ++k) {
    largest_sc = std::max(largest_sc, std::abs(d1[k] - d0[k]));
    largest_task = std::max(largest_task, std::abs(d0[k]));
  }
  ASSERT_GT(largest_sc, 1e-4);    // the SC part moves the weights...
  ASSERT_GT(largest_task, 1e-4);  // ...and so does the task part
  const double tolerance = 1e-3 * largest_sc + 1e-7;  // float rounding of the weights
  for (size_t k = 0; k < d0.size(); ++k) {
    ASSERT_NEAR(d2[k] - d0[k], 2.0 * (d1[k] - d0[k]), tolerance) << "weight " << k;
  }
}

TEST(FineTuneTest, NonFiniteOptionsAreRefusedBeforeAnyWork) {
  const data::Flight flight = SyntheticFlight(100);
  const std::vector<int> frames = FrameRange(0, 100);
  for (double bad : {std::nan(""), std::numeric_limits<double>::infinity(), -1.0}) {
    FineTuneOptions options = DeterministicOptions();
    options.lambda_sc = bad;
    EXPECT_THROW(BuildFineTuneItems(flight, frames, options), std::invalid_argument) << bad;
    options = DeterministicOptions();
    options.lr = bad;
    EXPECT_THROW(BuildFineTuneItems(flight, frames, options), std::invalid_argument) << bad;
    options = DeterministicOptions();
    options.dt_s = bad;
    EXPECT_THROW(BuildFineTuneItems(flight, frames, options), std::invalid_argument) << bad;
    options = DeterministicOptions();
    options.carry_error_s = bad;
    EXPECT_THROW(BuildFineTuneItems(flight, frames, options), std::invalid_argument) << bad;
  }
  FineTuneOptions options = DeterministicOptions();
  options.beta2 = 1.0;
  EXPECT_THROW(BuildFineTuneItems(flight, frames, options), std::invalid_argument);
}

// The rule by hand: the frame's start prediction plus the start's error at the source,
// phi on the circle (an error of 6.1 rad is one of 6.1 - 2 pi).
TEST(CarriedErrorTargetsTest, TheStartsErrorAtTheSourceCorrectsThePredictionAtTheFrame) {
  const std::vector<int> frames = {10, 11, 12};
  const std::vector<geometry::Pose4d> start = {{1.0, 0.2, -0.1, 3.0}, {2.0, 0.0, 0.3, -3.0}, {1.5, -0.4, 0.0, 0.5}};
  const std::vector<geometry::TaskTarget> targets = {{11, {2.5, 0.1, 0.2, 3.1}}};
  const std::vector<data::NearestTarget> nearest = {{0, 1, 0}, {2, 1, 0}};
  const std::vector<geometry::TaskTarget> carried = CarriedErrorTargets(frames, start, targets, nearest);
  ASSERT_EQ(carried.size(), 2u);
  const double phi_error = 6.1 - 2 * M_PI;  // 3.1 - (-3.0), on the circle
  EXPECT_EQ(carried[0].frame, 10);
  EXPECT_NEAR(carried[0].target.x, 1.5, 1e-12);
  EXPECT_NEAR(carried[0].target.y, 0.3, 1e-12);
  EXPECT_NEAR(carried[0].target.z, -0.2, 1e-12);
  EXPECT_NEAR(carried[0].target.phi, 3.0 + phi_error, 1e-12);
  EXPECT_EQ(carried[1].frame, 12);
  EXPECT_NEAR(carried[1].target.x, 2.0, 1e-12);
  EXPECT_NEAR(carried[1].target.y, -0.3, 1e-12);
  EXPECT_NEAR(carried[1].target.z, -0.1, 1e-12);
  EXPECT_NEAR(carried[1].target.phi, 0.5 + phi_error, 1e-12);
  EXPECT_THROW(CarriedErrorTargets(frames, std::vector<geometry::Pose4d>(2), targets, nearest), std::invalid_argument);
}

// FineTune adds one carried target for each frame data::NearestTargetsWithin finds
// near the t32 targets, says so, and adds none for ideal labels (every frame has one).
TEST(CarriedErrorTargetsTest, FineTuneCarriesToTheFramesNearTheT32Targets) {
  const data::Flight flight = SyntheticFlight(600);  // 5 s still runs, 0.25 s apart
  const std::vector<int> frames = FrameRange(0, 256);
  FineTuneOptions options = DeterministicOptions();
  options.labels = LabelSetup::kT32Sc128;
  options.fit_still_counts = true;
  options.task_whole_runs = true;
  options.epochs = 1;
  const FineTuneItems items = BuildFineTuneItems(flight, frames, options);
  const size_t near = data::NearestTargetsWithin(flight, frames, items.task, kUserCarryError_s).size();
  ASSERT_GT(near, 0u);
  ASSERT_LT(items.task.size() + near, frames.size());  // some frames are further than 2 s from any run
  nn::Network plain(nn::InitModel(nn::FrontnetSpec(), 1));
  EXPECT_EQ(FineTune(plain, flight, frames, options).task_items, static_cast<int>(items.task.size()));
  options.carry_error_s = kUserCarryError_s;
  nn::Network carrying(nn::InitModel(nn::FrontnetSpec(), 1));
  const FineTuneReport report = FineTune(carrying, flight, frames, options);
  EXPECT_EQ(report.task_items, static_cast<int>(items.task.size() + near));
  EXPECT_TRUE(std::any_of(report.notes.begin(), report.notes.end(),
                          [](const std::string& n) { return n.find("carried the start model's errors") == 0; }));
  options.labels = LabelSetup::kIdeal;
  nn::Network ideal(nn::InitModel(nn::FrontnetSpec(), 1));
  EXPECT_EQ(FineTune(ideal, flight, frames, options).task_items, 256);
}

}  // namespace
}  // namespace nanotune::train
