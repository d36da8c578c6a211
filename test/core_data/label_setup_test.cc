#include "core/data/label_setup.h"

#include <cmath>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

namespace nanotune::data {
namespace {

using geometry::Pose4d;
using ::testing::HasSubstr;

TEST(LabelSetupTest, NamesRoundTrip) {
  ASSERT_EQ(AllLabelSetups().size(), 7u);
  for (const LabelSetupSpec& spec : AllLabelSetups()) {
    EXPECT_EQ(ParseLabelSetup(spec.name), spec.setup);
    EXPECT_EQ(ToString(spec.setup), spec.name);
  }
  EXPECT_EQ(ParseLabelSetup("t32+sc128"), LabelSetup::kT32Sc128);
}

TEST(LabelSetupTest, UnknownNameListsTheValidOnes) {
  EXPECT_THAT([] { ParseLabelSetup("sc-magic"); },
              ::testing::ThrowsMessage<std::invalid_argument>(AllOf(
                  HasSubstr("'sc-magic'"),
                  HasSubstr("ideal, sc-perfect, sc-noisy, sc-unknown, sc-unknown-perfect, t32+sc, "
                            "t32+sc128"))));
}

TEST(LabelSetupTest, SpecsMatchThePaper) {
  EXPECT_TRUE(Spec(LabelSetup::kIdeal).task_all);
  EXPECT_FALSE(Spec(LabelSetup::kIdeal).state_consistency);
  EXPECT_EQ(Spec(LabelSetup::kScNoisy).drone_motion, DroneMotionSource::kOdometry);
  EXPECT_EQ(Spec(LabelSetup::kScNoisy).subject_motion, SubjectMotionSource::kTruth);
  EXPECT_EQ(Spec(LabelSetup::kScUnknownPerfect).drone_motion, DroneMotionSource::kTruth);
  EXPECT_EQ(Spec(LabelSetup::kScUnknownPerfect).subject_motion, SubjectMotionSource::kAssumedStill);
  EXPECT_EQ(Spec(LabelSetup::kT32Sc).task_still_count, 32);
  EXPECT_EQ(Spec(LabelSetup::kT32Sc).sc_still_count, 0);
  EXPECT_EQ(Spec(LabelSetup::kT32Sc128).sc_still_count, 128);
  // sc-unknown runs on onboard sensors only.
  const LabelSetupSpec& unknown = Spec(LabelSetup::kScUnknown);
  EXPECT_FALSE(unknown.NeedsLabels() || unknown.NeedsDroneTruth() || unknown.NeedsSubjectTruth());
}

Flight TwoFrameFlight() {
  Flight flight;
  flight.name = "two";
  for (int k = 0; k < 2; ++k) {
    Sample s;
    s.utime = k * 250000;
    s.odometry = {0.3 * k, 0.1 * k, 1.4, 0.2 * k};
    s.drone_truth = Pose4d{0.25 * k, 0.1 * k, 1.4, 0.25 * k};
    s.subject_truth = Pose4d{2.0 + 0.1 * k, 0.0, 1.7, 3.0};
    s.label = s.drone_truth->Between(*s.subject_truth);
    flight.samples.push_back(s);
  }
  return flight;
}

TEST(LabelSetupTest, MissingChannelsAreReportedBeforeWork) {
  Flight flight = TwoFrameFlight();
  flight.samples[1].drone_truth.reset();
  const std::vector<int> frames = {0, 1};
  EXPECT_NO_THROW(CheckFlightSupports(flight, frames, LabelSetup::kScUnknown));
  EXPECT_THAT([&] { CheckFlightSupports(flight, frames, LabelSetup::kScPerfect); },
              ::testing::ThrowsMessage<std::invalid_argument>(
                  AllOf(HasSubstr("sc-perfect"), HasSubstr("drone motion capture"), HasSubstr("frame 1"))));
}

TEST(LabelSetupTest, PairsTakeMotionsFromTheChosenSources) {
  const Flight flight = TwoFrameFlight();
  const std::vector<FrameIndexPair> index = {{0, 1}};
  const auto noisy = PosePairsFromFlight(flight, index, DroneMotionSource::kOdometry,
                                         SubjectMotionSource::kAssumedStill);
  EXPECT_NEAR(noisy[0].odometry_ij.x, 0.3, 1e-12);  // first odometry pose is the origin
  EXPECT_NEAR(noisy[0].odometry_ij.phi, 0.2, 1e-12);
  EXPECT_EQ(noisy[0].subject_motion_ij.Vector(), Pose4d::Identity().Vector());
  const auto perfect = PosePairsFromFlight(flight, index, DroneMotionSource::kTruth,
                                           SubjectMotionSource::kTruth);
  // With truth on both sides, the labels satisfy eq. 3 exactly.
  const double l1 = geometry::EvaluateStateConsistency(*flight.samples[0].label, *flight.samples[1].label,
                                                       perfect[0].odometry_ij,
                                                       perfect[0].subject_motion_ij)
                        .l1;
  EXPECT_LT(l1, 1e-12);
}

TEST(LabelSetupTest, PropagatedTargetsMatchTheLabelsWithPerfectOdometry) {
  // A still subject for 3 s; odometry equal to the truth, so propagation is exact.
  Flight flight;
  for (int k = 0; k < 13; ++k) {
    Sample s;
    s.utime = k * 250000;
    s.drone_truth = Pose4d{0.05 * k, -0.02 * k, 1.4, 0.03 * k};
    s.odometry = *s.drone_truth;
    s.subject_truth = Pose4d{2.0, 0.5, 1.7, -2.0};
    s.label = s.drone_truth->Between(*s.subject_truth);
    flight.samples.push_back(s);
  }
  const std::vector<int> frames = {3, 7, 12};
  const auto targets = PropagatedStillTargets(flight, frames);
  ASSERT_EQ(targets.size(), 3u);
  for (const auto& t : targets) {
    EXPECT_LT(geometry::PoseDifference(t.target, *flight.samples[t.frame].label).norm(), 1e-12);
  }
}

// A subject standing at one world pose while the drone wobbles about a hover point:
// the operator states the subject's pose from that point (the mean of the drone's
// poses), so each frame's eq. 2 target is the frame's label exactly (odometry = truth).
TEST(LabelSetupTest, HoldTargetsCarryTheStatedPoseFromTheHoverPointToEachFrame) {
  Flight flight;
  const Pose4d subject{2.0, 0.5, 1.7, -2.0};
  const double wobble[] = {0.1, -0.1, 0.05, -0.05, 0.0};  // sums to 0: the hover point is (0, 0, 1.4, 0.3)
  for (int k = 0; k < 8; ++k) {
    Sample s;
    s.utime = 1'000'000 + k * 250'000;
    const double w = k < 5 ? wobble[k] : 0.3 * k;
    s.drone_truth = Pose4d{w, -w, 1.4 + 0.5 * w, 0.3 + w};
    s.odometry = *s.drone_truth;
    s.subject_truth = subject;
    s.label = s.drone_truth->Between(subject);
    flight.samples.push_back(s);
  }
  const Pose4d hover{0.0, 0.0, 1.4, 0.3};
  // Frames 0..4 held (utimes 1.0 .. 2.0 s, both ends inclusive).
  flight.holds.push_back({1'000'000, 2'000'000, hover.Between(subject)});
  const std::vector<int> all = {0, 1, 2, 3, 4, 5, 6, 7};
  EXPECT_EQ(HeldFrames(flight, all), (std::vector<int>{0, 1, 2, 3, 4}));
  const std::vector<HeldRun> runs = HeldRuns(flight);
  ASSERT_EQ(runs.size(), 1u);
  EXPECT_EQ(runs[0].run, (FrameRun{0, 5}));
  EXPECT_LT(geometry::PoseDifference(runs[0].hover, hover).norm(), 1e-12);
  const auto targets = HoldTargets(flight, HeldFrames(flight, all));
  ASSERT_EQ(targets.size(), 5u);
  for (const auto& t : targets) {
    EXPECT_LT(geometry::PoseDifference(t.target, *flight.samples[t.frame].label).norm(), 1e-12) << t.frame;
  }
  EXPECT_THAT([&] { HoldTargets(flight, std::vector<int>{5}); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("frame 5 is not in a hold")));
  // A hold between frames covers none, and gives no run.
  flight.holds = {{2'100'000, 2'200'000, hover}};
  EXPECT_TRUE(HeldRuns(flight).empty());
}

// The t32 setups take still frames and labels from holds: without motion capture a
// held flight supports them; one without holds does not.
TEST(LabelSetupTest, HoldsStandInForSubjectMotionCaptureForTheT32Setups) {
  Flight flight;
  for (int k = 0; k < 8; ++k) {
    Sample s;
    s.utime = 1'000'000 + k * 250'000;
    s.odometry = Pose4d{0.1 * k, 0.0, 1.4, 0.0};
    flight.samples.push_back(s);
  }
  const std::vector<int> all = {0, 1, 2, 3, 4, 5, 6, 7};
  EXPECT_THROW(CheckFlightSupports(flight, all, LabelSetup::kT32Sc128), std::invalid_argument);
  flight.holds.push_back({1'000'000, 2'000'000, Pose4d{1.5, 0.0, 0.0, 0.0}});
  EXPECT_NO_THROW(CheckFlightSupports(flight, all, LabelSetup::kT32Sc128));
  EXPECT_NO_THROW(CheckFlightSupports(flight, all, LabelSetup::kT32Sc));
  EXPECT_THROW(CheckFlightSupports(flight, all, LabelSetup::kIdeal), std::invalid_argument);
  EXPECT_THROW(CheckFlightSupports(flight, all, LabelSetup::kScNoisy), std::invalid_argument);
}

// Frames 0.25 s apart, utime k * 250 ms, except where `utimes_ms` says otherwise.
Flight FlightAtTimes(std::initializer_list<int64_t> utimes_ms) {
  Flight flight;
  flight.name = "timed";
  for (const int64_t ms : utimes_ms) {
    Sample s;
    s.utime = ms * 1000;
    flight.samples.push_back(s);
  }
  return flight;
}

TEST(NearestTargetsWithinTest, EachUntargetedFrameTakesTheNearestTargetWithinTheHorizon) {
  // flight frames 0..9 at 0, 0.25, ..., 2.25 s, except frame 9 at 6 s
  const Flight flight = FlightAtTimes({0, 250, 500, 750, 1000, 1250, 1500, 1750, 2000, 6000});
  const std::vector<int> frames = {0, 1, 2, 3, 4, 5, 6, 8, 9};  // frame 7 is not in the set
  // targets at frames 1 and 6, and one at frame 7, outside the set: never a source
  const std::vector<geometry::TaskTarget> targets = {{6, {}}, {1, {}}, {7, {}}};
  const std::vector<NearestTarget> nearest = NearestTargetsWithin(flight, frames, targets, 0.6);
  // positions in `frames`: frame 0 (0.25 s from 1), 2 (0.25 s), 3 (0.5 s from 1, 0.75 s
  // from 6: 1), 4 (0.5 s from 6), 5 (0.25 s from 6), 8 (0.5 s from 6); frame 9 is 4.5 s
  // from the nearest.
  const std::vector<NearestTarget> expected = {{0, 1, 1}, {2, 1, 1}, {3, 1, 1}, {4, 6, 0}, {5, 6, 0}, {7, 6, 0}};
  EXPECT_EQ(nearest, expected);
}

TEST(NearestTargetsWithinTest, ATieGoesToTheEarlierTargetAndAZeroHorizonCarriesNothing) {
  const Flight flight = FlightAtTimes({0, 250, 500});
  const std::vector<int> frames = {0, 1, 2};
  const std::vector<geometry::TaskTarget> targets = {{0, {}}, {2, {}}};
  EXPECT_EQ(NearestTargetsWithin(flight, frames, targets, 0.25), (std::vector<NearestTarget>{{1, 0, 0}}));
  EXPECT_TRUE(NearestTargetsWithin(flight, frames, targets, 0.0).empty());
  EXPECT_TRUE(NearestTargetsWithin(flight, frames, {}, 10.0).empty());
}

TEST(NearestTargetsWithinTest, BadHorizonsAndUnorderedFramesAreRefused) {
  const Flight flight = FlightAtTimes({0, 250});
  const std::vector<int> frames = {0, 1};
  EXPECT_THAT([&] { NearestTargetsWithin(flight, frames, {}, -1.0); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("horizon")));
  EXPECT_THAT([&] { NearestTargetsWithin(flight, frames, {}, std::nan("")); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("horizon")));
  const std::vector<int> unordered = {1, 0};
  EXPECT_THAT([&] { NearestTargetsWithin(flight, unordered, {}, 1.0); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("increasing order")));
}

}  // namespace
}  // namespace nanotune::data
