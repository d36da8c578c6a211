#include "core/data/label_setup.h"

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

}  // namespace
}  // namespace nanotune::data
