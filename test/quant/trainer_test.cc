// The integer training step: each method trains exactly what nn::Trains says, the
// backward stops at nn::FirstTrainedLayer, and results are bit-identical across runs
// and thread counts.
#include <gtest/gtest.h>

#include <random>

#include "core/nn/finetune_mode.h"
#include "quant/int/int_trainer.h"
#include "test/quant/random_int_model.h"

namespace nanotune::quant {
namespace {

std::vector<uint8_t> RandomImages(const IntModel& model, int n, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<uint8_t> images(n * model.input_count());
  for (auto& v : images) v = static_cast<uint8_t>(rng());
  return images;
}

std::vector<LearningRates> Rates(const IntTrainer& trainer, const IntModel& model) {
  std::vector<LearningRates> rates;
  for (const TrainedTensor& t : trainer.trained()) {
    const Stage& s = model.stages[t.stage];
    const int64_t row = t.role == TensorRole::kWeight ? s.taps() : 1;
    rates.push_back({std::vector<int64_t>(s.out_c, int64_t{50} << 16), row});
  }
  return rates;
}

// Three steps of training from the random model; returns the trained model.
IntModel TrainSteps(nn::FineTuneMode mode, int threads, std::vector<int32_t>* predictions = nullptr) {
  const nn::ModelSpec spec = testing::SmallSpec();
  IntModel model = testing::RandomIntModel(spec, 31);
  IntTrainer trainer(&model, spec, {.mode = mode, .dropout = true, .dropout_seed = 5, .threads = threads});
  const std::vector<LearningRates> rates = Rates(trainer, model);
  for (uint64_t step = 0; step < 3; ++step) {
    const std::vector<uint8_t> images = RandomImages(model, 5, 100 + step);
    const std::span<const int32_t> out = trainer.Forward(images, 5, step);
    std::vector<int64_t> grad(out.size());
    for (size_t k = 0; k < out.size(); ++k) grad[k] = (out[k] > 1000 ? 1 : -1) * (int64_t{1} << 30);  // L1 to 1000
    trainer.Backward(grad, -40);
    trainer.AdamStep(rates);
    if (predictions) predictions->assign(out.begin(), out.end());
  }
  return model;
}

bool SameParameters(const Stage& a, const Stage& b) {
  return a.weight_master == b.weight_master && a.multiplier == b.multiplier && a.offset == b.offset;
}

TEST(IntTrainer, EachMethodTrainsExactlyWhatTheRulesSay) {
  const nn::ModelSpec spec = testing::SmallSpec();
  const IntModel initial = testing::RandomIntModel(spec, 31);
  for (nn::FineTuneMode mode : nn::AllFineTuneModes()) {
    const IntModel trained = TrainSteps(mode, 1);
    for (size_t s = 0; s < initial.stages.size(); ++s) {
      const Stage& a = initial.stages[s];
      const Stage& b = trained.stages[s];
      if (!a.has_parameters()) continue;
      const bool weight = nn::Trains(mode, spec, a.spec_layer, nn::ParamRole::kWeight);
      const bool multiplier = a.bn_layer >= 0 && nn::Trains(mode, spec, a.bn_layer, nn::ParamRole::kWeight);
      const bool offset = (a.bn_layer >= 0 && nn::Trains(mode, spec, a.bn_layer, nn::ParamRole::kBias)) ||
                          nn::Trains(mode, spec, a.spec_layer, nn::ParamRole::kBias);
      EXPECT_EQ(a.weight_master != b.weight_master, weight) << ToString(mode) << " stage " << s;
      EXPECT_EQ(a.multiplier != b.multiplier, multiplier) << ToString(mode) << " stage " << s;
      EXPECT_EQ(a.offset != b.offset, offset) << ToString(mode) << " stage " << s;
    }
  }
}

TEST(IntTrainer, BitIdenticalAcrossRunsAndThreadCounts) {
  for (nn::FineTuneMode mode : {nn::FineTuneMode::kAll, nn::FineTuneMode::kBiasOnly}) {
    std::vector<int32_t> p1, p1_again, p3;
    const IntModel one = TrainSteps(mode, 1, &p1);
    const IntModel again = TrainSteps(mode, 1, &p1_again);
    const IntModel three = TrainSteps(mode, 3, &p3);
    EXPECT_EQ(p1, p1_again);
    EXPECT_EQ(p1, p3);
    for (size_t s = 0; s < one.stages.size(); ++s) {
      EXPECT_TRUE(SameParameters(one.stages[s], again.stages[s])) << "stage " << s;
      EXPECT_TRUE(SameParameters(one.stages[s], three.stages[s])) << "stage " << s;
    }
  }
}

TEST(IntTrainer, InferenceMatchesTrainingForwardWithoutDropout) {
  const nn::ModelSpec spec = testing::SmallSpec();
  IntModel model = testing::RandomIntModel(spec, 32);
  const std::vector<uint8_t> images = RandomImages(model, 4, 9);
  IntTrainer trainer(&model, spec, {.mode = nn::FineTuneMode::kAll, .dropout = false, .threads = 2});
  const std::span<const int32_t> trained = trainer.Forward(images, 4, 0);
  const std::vector<int32_t> predicted = PredictQ16(model, images, 4, 1);
  EXPECT_EQ(std::vector<int32_t>(trained.begin(), trained.end()), predicted);
}

TEST(IntTrainer, KeptBytesFollowTheMethod) {
  const nn::ModelSpec spec = testing::SmallSpec();
  IntModel model = testing::RandomIntModel(spec, 33);
  auto kept = [&](nn::FineTuneMode mode) { return IntTrainer(&model, spec, {.mode = mode}).KeptBytesPerFrame(); };
  const Stage& conv1 = model.stages[2];
  const Stage& dropout = model.stages[3];
  // fc: only the fc input (the dropout output).
  EXPECT_EQ(kept(nn::FineTuneMode::kLastLayerOnly), dropout.out_count());
  // bias: conv outputs (masks), pool argmax, no layer inputs (no weight trains) except none.
  const int64_t bias = model.stages[0].out_count() + model.stages[1].out_count() + conv1.out_count();
  EXPECT_EQ(kept(nn::FineTuneMode::kBiasOnly), bias);
  // all: + the image, the pool output (conv1's input) and the fc input.
  EXPECT_EQ(kept(nn::FineTuneMode::kAll), bias + model.input_count() + model.stages[1].out_count() + dropout.out_count());
}

}  // namespace
}  // namespace nanotune::quant
