// `method: auto` on candidates whose errors are known by construction
// (test/core_train/candidate_models_util.h): the train callback hands out, per method, a
// copy of the live model with its x output moved by a chosen share of the median error
// (1: the L1-best shift; 0.5: half way, better but less; -1: as far the other way;
// 2: past the best by as much, about as good as the start, while its blend 0.5 is the best).
#include "core/train/method_choice.h"

#include <map>
#include <numeric>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

#include "test/common/synthetic_flight_util.h"
#include "test/core_train/candidate_models_util.h"

namespace nanotune::train {
namespace {

using nn::FineTuneMode;
using ::testing::HasSubstr;

class MethodChoiceTest : public ::testing::Test {
 protected:
  void SetUp() override {
    flight_ = SyntheticFlight(400);
    held_back_.resize(100);
    std::iota(held_back_.begin(), held_back_.end(), 300);
    base_ = nn::InitModel(nn::FrontnetSpec(), 5);
    median_x_ = MedianError(base_, flight_, held_back_, 0);
  }
  // Each method's candidate moves x by shares.at(method) x the median error.
  TrainWithMethod Shifts(const std::map<FineTuneMode, double>& shares) {
    return [this, shares](FineTuneMode method) {
      nn::Model model = base_;
      HeadBias(model)[0] += static_cast<float>(shares.at(method) * median_x_);
      FineTuneReport report;
      report.notes = {"trained " + std::string(nn::ToString(method))};
      return std::pair(model, report);
    };
  }
  data::Flight flight_;
  std::vector<int> held_back_;
  nn::Model base_;
  double median_x_ = 0.0;
};

TEST_F(MethodChoiceTest, TheLargestPassingDropIsChosenAndEveryMethodIsCheckedAtTheBonferroniLevel) {
  const MethodChoice choice =
      ChooseMethod(base_, flight_, held_back_, kAutoMethods,
                   Shifts({{FineTuneMode::kBatchNormOnly, -1.0}, {FineTuneMode::kBiasAndLastLayer, 0.5},
                           {FineTuneMode::kAll, 1.0}}),
                   {}, kTrainedOnly);
  ASSERT_EQ(choice.trials.size(), 3u);
  EXPECT_EQ(choice.trials[0].method, FineTuneMode::kBatchNormOnly);
  EXPECT_FALSE(choice.trials[0].check.passed);
  EXPECT_TRUE(choice.trials[1].check.passed) << choice.trials[1].check.message;
  EXPECT_TRUE(choice.trials[2].check.passed) << choice.trials[2].check.message;
  EXPECT_EQ(choice.best().method, FineTuneMode::kAll);
  EXPECT_GT(choice.trials[2].check.mean.drop.mean, choice.trials[1].check.mean.drop.mean);
  // The chosen model is that method's candidate, and its report came with it.
  nn::Model chosen = choice.model;
  EXPECT_FLOAT_EQ(HeadBias(chosen)[0], HeadBias(base_)[0] + static_cast<float>(median_x_));
  EXPECT_EQ(choice.best().report.notes.at(0), "trained all");
  // 1 - 0.10 / 3 for the mean, and a quarter of that for each output.
  for (const MethodTrial& trial : choice.trials) {
    EXPECT_THAT(trial.check.message, HasSubstr("96.7% bounds"));
    EXPECT_THAT(trial.check.message, HasSubstr("outputs 99.2%"));
    EXPECT_THAT(trial.check.message, HasSubstr(std::string(nn::ToString(trial.method)) + ": "));
  }
}

TEST_F(MethodChoiceTest, ABlendWithTheLiveModelIsACandidateOfItsOwn) {
  // bias_fc overshoots the best shift by as much as the start misses it: as a whole it
  // gains nothing, halfway back it is the best there is.
  const MethodChoice choice =
      ChooseMethod(base_, flight_, held_back_, kAutoMethods,
                   Shifts({{FineTuneMode::kBatchNormOnly, -1.0}, {FineTuneMode::kBiasAndLastLayer, 2.0},
                           {FineTuneMode::kAll, 0.5}}),
                   {});
  ASSERT_EQ(choice.trials.size(), kAutoMethods.size() * kAutoBlends.size());
  EXPECT_EQ(choice.trials[2].method, FineTuneMode::kBiasAndLastLayer);
  EXPECT_EQ(choice.trials[2].blend, 1.0);
  EXPECT_FALSE(choice.trials[2].check.passed) << choice.trials[2].check.message;
  EXPECT_EQ(choice.best().method, FineTuneMode::kBiasAndLastLayer);
  EXPECT_EQ(choice.best().blend, 0.5);
  EXPECT_TRUE(choice.best().check.passed) << choice.best().check.message;
  EXPECT_EQ(choice.best().Name(), "bias_fc, blend 0.5");
  nn::Model chosen = choice.model;
  EXPECT_NEAR(HeadBias(chosen)[0], HeadBias(base_)[0] + median_x_, 1e-5);
  // Six candidates: 1 - 0.10 / 6 for the mean, a quarter of that for each output.
  for (const MethodTrial& trial : choice.trials) {
    EXPECT_THAT(trial.check.message, HasSubstr("98.3% bounds"));
    EXPECT_THAT(trial.check.message, HasSubstr("outputs 99.6%"));
    EXPECT_THAT(trial.check.message, HasSubstr(trial.Name() + ": "));
  }
}

TEST_F(MethodChoiceTest, BlendsOutsideTheSegmentAreRefused) {
  const auto shifts = Shifts({{FineTuneMode::kAll, 1.0}});
  const std::array<FineTuneMode, 1> all = {FineTuneMode::kAll};
  for (const double blend : {0.0, -0.5, 1.5}) {
    const std::array<double, 1> blends = {blend};
    EXPECT_THROW(ChooseMethod(base_, flight_, held_back_, all, shifts, {}, blends), std::invalid_argument) << blend;
  }
  EXPECT_THROW(ChooseMethod(base_, flight_, held_back_, all, shifts, {}, {}), std::invalid_argument);
}

TEST_F(MethodChoiceTest, WhenNonePassesTheLeastBadIsReportedRefused) {
  const MethodChoice choice =
      ChooseMethod(base_, flight_, held_back_, kAutoMethods,
                   Shifts({{FineTuneMode::kBatchNormOnly, -2.0}, {FineTuneMode::kBiasAndLastLayer, -0.5},
                           {FineTuneMode::kAll, -1.0}}),
                   {});
  EXPECT_EQ(choice.best().method, FineTuneMode::kBiasAndLastLayer);
  EXPECT_FALSE(choice.best().check.passed);
  EXPECT_THAT(choice.best().check.message, HasSubstr("refused"));
}

TEST_F(MethodChoiceTest, NoMethodsIsAnError) {
  EXPECT_THROW(ChooseMethod(base_, flight_, held_back_, {}, Shifts({}), {}), std::invalid_argument);
}

}  // namespace
}  // namespace nanotune::train
