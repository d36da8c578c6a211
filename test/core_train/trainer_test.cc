#include <algorithm>
#include <cmath>
#include <limits>
#include <numbers>

#include <gtest/gtest.h>

#include "core/nn/network.h"
#include "core/train/pose_loss.h"
#include "core/train/trainer.h"
#include "test/core_train/random_objective_util.h"

namespace nanotune::train {
namespace {

TEST(PoseL1LossTest, MeanOverOutputsWithAngleOnTheCircle) {
  nn::Tensor pred(nn::Shape{2, 4, 1, 1});
  const float values[] = {1.0f, 0.5f, 0.0f, 3.1f, 2.0f, -1.0f, 0.25f, 0.0f};
  std::copy(values, values + 8, pred.data());
  const std::vector<geometry::Pose4d> targets = {{1.5, 0.5, 0.1, -3.1}, {2.0, -2.0, 0.0, 1.0}};
  nn::Tensor grad;
  const double loss = PoseL1Loss(pred, targets, &grad);
  // |3.1 - (-3.1)| on the circle is 2 pi - 6.2.
  const double wrapped = 2 * std::numbers::pi - 6.2;
  const double expected = (0.5 + 0 + 0.1 + wrapped + 0 + 1.0 + 0.25 + 1.0) / 8.0;
  EXPECT_NEAR(loss, expected, 1e-6);
  const float g = 1.0f / 8.0f;
  EXPECT_FLOAT_EQ(grad.at(0, 0, 0, 0), -g);
  EXPECT_FLOAT_EQ(grad.at(0, 1, 0, 0), 0.0f);  // equal: no gradient
  EXPECT_FLOAT_EQ(grad.at(0, 3, 0, 0), -g);    // 3.1 is "behind" -3.1 across pi
  EXPECT_FLOAT_EQ(grad.at(1, 1, 0, 0), g);
}

TEST(PoseL1LossTest, RejectsMismatchedTargets) {
  nn::Tensor pred(nn::Shape{2, 4, 1, 1});
  std::vector<geometry::Pose4d> one(1);
  EXPECT_THROW(PoseL1Loss(pred, one, nullptr), std::invalid_argument);
}

TEST(EpochOrderTest, IsASeededPermutation) {
  const auto a = EpochOrder(100, 7, 1, true);
  const auto b = EpochOrder(100, 7, 1, true);
  const auto c = EpochOrder(100, 7, 2, true);
  EXPECT_EQ(a, b);
  EXPECT_NE(a, c);
  auto sorted = a;
  std::sort(sorted.begin(), sorted.end());
  for (int i = 0; i < 100; ++i) EXPECT_EQ(sorted[i], i);
  const auto plain = EpochOrder(5, 7, 1, false);
  EXPECT_EQ(plain, (std::vector<int64_t>{0, 1, 2, 3, 4}));
}

TEST(TrainerTest, FitsASmallSetAndReportsEveryEpoch) {
  // Last-layer training on a fixed small set is a convex L1 problem: the loss falls.
  nn::Network network(nn::InitModel(nn::FrontnetSpec(), 9));
  network.ConfigureTraining({.mode = nn::FineTuneMode::kLastLayerOnly, .dropout = false});
  RandomObjective objective(16, 5);
  TrainerOptions options;
  options.epochs = 30;
  options.batch_size = 8;
  options.progress = false;
  options.adam.lr = 1e-2;
  const TrainResult result = Train(network, objective, options);
  ASSERT_EQ(result.epochs.size(), 30u);
  EXPECT_EQ(result.frames, 30 * 16);
  EXPECT_LT(result.epochs.back().loss, 0.5 * result.epochs.front().loss);
  for (size_t i = 0; i < result.epochs.size(); ++i) EXPECT_EQ(result.epochs[i].epoch, static_cast<int>(i) + 1);
}

TEST(TrainerTest, ShowsProgressOnATerminalOnly) {
  // gtest captures stderr into a file, as a pipe or a log would: asked for progress,
  // the trainer must leave it empty there (carriage-return lines belong on a terminal).
  nn::Network network(nn::InitModel(nn::FrontnetSpec(), 9));
  network.ConfigureTraining({.mode = nn::FineTuneMode::kLastLayerOnly, .dropout = false});
  RandomObjective objective(16, 5);
  TrainerOptions options;
  options.epochs = 2;
  options.batch_size = 8;
  options.progress = true;
  testing::internal::CaptureStderr();
  const TrainResult result = Train(network, objective, options);
  EXPECT_EQ(testing::internal::GetCapturedStderr(), "");
  EXPECT_EQ(result.epochs.size(), 2u);
}

TEST(TrainerTest, RejectsImpossibleOptions) {
  nn::Network network(nn::InitModel(nn::FrontnetSpec(), 9));
  RandomObjective objective(4, 5);
  TrainerOptions options;
  options.batch_size = 0;
  EXPECT_THROW(Train(network, objective, options), std::invalid_argument);
  RandomObjective empty(0, 5);
  options.batch_size = 4;
  EXPECT_THROW(Train(network, empty, options), std::invalid_argument);
}

// An objective whose loss turns NaN at its third batch (a diverged run, bad labels).
class NanAfterTwoBatches : public RandomObjective {
 public:
  using RandomObjective::RandomObjective;
  double Loss(const nn::Tensor& predictions, nn::Tensor* grad) override {
    const double loss = RandomObjective::Loss(predictions, grad);
    return ++calls_ >= 3 ? std::nan("") : loss;
  }

 private:
  int calls_ = 0;
};

TEST(TrainerTest, StopsWithAnErrorNamingTheBatchWhenTheLossIsNotFinite) {
  nn::Network network(nn::InitModel(nn::FrontnetSpec(), 9));
  network.ConfigureTraining({.mode = nn::FineTuneMode::kLastLayerOnly, .dropout = false});
  NanAfterTwoBatches objective(8, 5);
  TrainerOptions options;
  options.batch_size = 4;  // 2 batches per epoch: the third is epoch 2, batch 1
  options.progress = false;
  try {
    Train(network, objective, options);
    FAIL() << "a NaN loss must stop the run";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("epoch 2, batch 1 of 2"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("nan"), std::string::npos) << e.what();
  }
}

TEST(TrainerTest, StopsWhenTheParametersBlowUp) {
  nn::Network network(nn::InitModel(nn::FrontnetSpec(), 9));
  network.ConfigureTraining({.mode = nn::FineTuneMode::kLastLayerOnly, .dropout = false});
  RandomObjective objective(4, 5);
  TrainerOptions options;
  options.adam.lr = 1e38;  // finite, but the weights it makes overflow the next forward
  options.progress = false;
  try {
    Train(network, objective, options);
    FAIL() << "a run whose parameters overflow must stop";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("diverged at epoch"), std::string::npos) << e.what();
  }
}

// An objective whose loss stays finite while one gradient value of its second batch
// is infinite: only the check of the parameters after the step can catch it.
class InfiniteGradientAtSecondBatch : public RandomObjective {
 public:
  using RandomObjective::RandomObjective;
  double Loss(const nn::Tensor& predictions, nn::Tensor* grad) override {
    const double loss = RandomObjective::Loss(predictions, grad);
    if (++calls_ == 2) (*grad)[grad->size() - 1] = std::numeric_limits<float>::infinity();
    return loss;
  }

 private:
  int calls_ = 0;
};

TEST(TrainerTest, StopsNamingTheParameterThatIsNoLongerFinite) {
  nn::Network network(nn::InitModel(nn::FrontnetSpec(), 9));
  network.ConfigureTraining({.mode = nn::FineTuneMode::kLastLayerOnly, .dropout = false});
  InfiniteGradientAtSecondBatch objective(8, 5);
  TrainerOptions options;
  options.batch_size = 4;
  options.progress = false;
  try {
    Train(network, objective, options);
    FAIL() << "a step that makes a parameter NaN must stop the run";
  } catch (const std::runtime_error& e) {
    EXPECT_NE(std::string(e.what()).find("epoch 1, batch 2 of 2"), std::string::npos) << e.what();
    EXPECT_NE(std::string(e.what()).find("is no longer finite"), std::string::npos) << e.what();
  }
}

TEST(TrainerTest, RejectsNonFiniteLearningRatesAndBetasBeforeAnyWork) {
  nn::Network network(nn::InitModel(nn::FrontnetSpec(), 9));
  network.ConfigureTraining({.mode = nn::FineTuneMode::kLastLayerOnly, .dropout = false});
  RandomObjective objective(4, 5);
  TrainerOptions options;
  options.progress = false;
  for (double lr : {std::nan(""), std::numeric_limits<double>::infinity(), 0.0, -1e-3}) {
    options.adam.lr = lr;
    EXPECT_THROW(Train(network, objective, options), std::invalid_argument) << lr;
  }
  options.adam.lr = 1e-3;
  options.adam.beta2 = 1.0;
  EXPECT_THROW(Train(network, objective, options), std::invalid_argument);
}

}  // namespace
}  // namespace nanotune::train
