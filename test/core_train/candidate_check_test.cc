// The candidate check on models whose errors are known by construction: the current
// model and copies of it whose final layer's bias moves one output by a chosen amount.
// Moving an output by the median of its errors minimises its L1 error (the median
// minimises the sum of absolute deviations), so that copy is better in that output and
// equal in the others; the real fine-tuned cases are in candidate_check_flight_test.cc.
#include "core/train/candidate_check.h"

#include <algorithm>
#include <cmath>
#include <limits>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "core/nn/network.h"
#include "core/train/finetune.h"
#include "test/common/synthetic_flight_util.h"
#include "test/core_train/candidate_models_util.h"

namespace nanotune::train {
namespace {

using ::testing::HasSubstr;

class CandidateCheckTest : public ::testing::Test {
 protected:
  void SetUp() override {
    flight_ = SyntheticFlight(400);  // 100 s at 4 Hz
    held_back_ = FrameRange(300, 400);
    base_ = nn::InitModel(nn::FrontnetSpec(), 5);
    // A candidate closer to the labels in x by construction.
    better_ = base_;
    HeadBias(better_)[0] += static_cast<float>(MedianError(base_, flight_, held_back_, 0));
  }
  data::Flight flight_;
  std::vector<int> held_back_;
  nn::Model base_, better_;
};

TEST_F(CandidateCheckTest, ABetterModelOnLabelledFramesPasses) {
  const CandidateCheck check = CheckCandidate(base_, better_, flight_, held_back_);
  EXPECT_EQ(check.evidence, CheckEvidence::kLabels);
  EXPECT_EQ(check.labelled_frames, 100);
  EXPECT_TRUE(check.passed) << check.message;
  EXPECT_GT(check.outputs[0].drop.lower, 0.0);
  // The other outputs are the same model's: no change at all.
  for (int k = 1; k < 4; ++k) EXPECT_DOUBLE_EQ(check.outputs[k].drop.mean, 0.0);
  EXPECT_THAT(check.message, HasSubstr("passed"));
}

TEST_F(CandidateCheckTest, AWorseModelIsRefusedNamingTheOutput) {
  const CandidateCheck check = CheckCandidate(better_, base_, flight_, held_back_);
  EXPECT_FALSE(check.passed);
  EXPECT_LT(check.outputs[0].drop.upper, 0.0);
  EXPECT_THAT(check.message, HasSubstr("output x worse beyond its bound"));
}

TEST_F(CandidateCheckTest, OneOutputWorseRefusesEvenWhenTheMeanImproves) {
  // x much better, z moved away from its labels: the mean drops, z's own bound says worse.
  nn::Model mixed = better_;
  HeadBias(mixed)[2] -= static_cast<float>(std::copysign(0.2, MedianError(base_, flight_, held_back_, 2)));
  const CandidateCheck check = CheckCandidate(base_, mixed, flight_, held_back_);
  EXPECT_GT(check.mean.drop.lower, 0.0);
  EXPECT_LT(check.outputs[2].drop.upper, 0.0);
  EXPECT_FALSE(check.passed) << check.message;
  EXPECT_THAT(check.message, HasSubstr("output z worse"));
}

TEST_F(CandidateCheckTest, AnOutputThatStopsVaryingIsACollapse) {
  nn::Model collapsed = better_;
  nn::Tensor& w = HeadWeight(collapsed);
  const int64_t inputs = w.size() / 4;
  for (int64_t k = 0; k < inputs; ++k) w[3 * inputs + k] = 0.0f;  // phi = its bias for every frame
  const CandidateCheck check = CheckCandidate(base_, collapsed, flight_, held_back_);
  EXPECT_TRUE(check.degenerate);
  EXPECT_FALSE(check.passed);
  EXPECT_NEAR(check.spread_ratio[3], 0.0, 1e-6);
  EXPECT_THAT(check.message, HasSubstr("output phi collapsed"));
}

TEST_F(CandidateCheckTest, NonFiniteParametersAreRefusedFirst) {
  nn::Model broken = better_;
  HeadBias(broken)[1] = std::numeric_limits<float>::quiet_NaN();
  const CandidateCheck check = CheckCandidate(base_, broken, flight_, held_back_);
  EXPECT_FALSE(check.finite);
  EXPECT_FALSE(check.passed);
  EXPECT_THAT(check.message, HasSubstr("non-finite"));
}

TEST_F(CandidateCheckTest, WithoutLabelsThePairsDecideAndNoChangeIsNoEvidence) {
  data::Flight unlabelled = flight_;
  for (data::Sample& s : unlabelled.samples) {
    s.label.reset();
    s.subject_truth.reset();
    s.drone_truth.reset();
  }
  const CandidateCheck same = CheckCandidate(base_, base_, unlabelled, held_back_);
  EXPECT_EQ(same.evidence, CheckEvidence::kPairs);
  EXPECT_GE(same.pairs, 32);
  EXPECT_DOUBLE_EQ(same.dt_s, 2.0);
  EXPECT_FALSE(same.passed);
  EXPECT_THAT(same.message, HasSubstr("no significant improvement"));
}

TEST_F(CandidateCheckTest, TooLittleEvidenceIsARefusalThatSaysWhatIsMissing) {
  data::Flight unlabelled = flight_;
  for (data::Sample& s : unlabelled.samples) s.label.reset();
  // 6 held-back frames (1.25 s): no labels, and with the subject's motion capture the
  // still pairs among them are few.
  const CandidateCheck check = CheckCandidate(base_, better_, unlabelled, FrameRange(394, 400));
  EXPECT_EQ(check.evidence, CheckEvidence::kNone);
  EXPECT_FALSE(check.passed);
  EXPECT_THAT(check.message, HasSubstr("needs 32 labelled frames or 32 still pairs"));
  EXPECT_THAT(check.message, HasSubstr("has 0 and"));
}

TEST_F(CandidateCheckTest, TheVerdictIsDeterministic) {
  const CandidateCheck a = CheckCandidate(base_, better_, flight_, held_back_, {.seed = 3});
  const CandidateCheck b = CheckCandidate(base_, better_, flight_, held_back_, {.seed = 3, .threads = 1});
  EXPECT_EQ(a.mean.drop.lower, b.mean.drop.lower);
  EXPECT_EQ(a.message, b.message);
}

TEST(HoldBackSplitTest, TheLastFractionIsHeldBack) {
  const HoldBackSplit split = SplitHoldBack(FrameRange(10, 30), 0.25);
  EXPECT_EQ(split.train, FrameRange(10, 25));
  EXPECT_EQ(split.held_back, FrameRange(25, 30));
  EXPECT_THROW(SplitHoldBack(FrameRange(0, 3), 0.25), std::invalid_argument);
  EXPECT_THROW(SplitHoldBack(FrameRange(0, 30), 1.0), std::invalid_argument);
}

}  // namespace
}  // namespace nanotune::train
