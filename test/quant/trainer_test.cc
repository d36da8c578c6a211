// The integer training step: each method trains exactly what nn::Trains says, the
// backward stops at nn::FirstTrainedLayer, and results are bit-identical across runs
// and thread counts.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <memory>
#include <random>
#include <string>

#include "core/nn/finetune_mode.h"
#include "core/nn/model_spec.h"
#include "core/util/cpu_isa.h"
#include "core/util/mix64.h"
#include "quant/int/int_trainer.h"
#include "quant/int/kernels.h"
#include "test/quant/random_int_model.h"
#include "test/quant/step_digests.h"

namespace nanotune::quant {
namespace {

using testing::RandomImages;
using testing::StepDigests;
using testing::TrainSteps;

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

// Run by the test below in a child process at one level (the level is fixed for a
// process): prints the digests. Skipped when not asked for.
TEST(IntTrainer, DigestsAtTheLevelInUse) {
  if (std::getenv("NANOTUNE_PRINT_STEP_DIGESTS") == nullptr) GTEST_SKIP() << "run by EveryLevelTrainsToTheSameBits";
  for (const auto& [mode, digest] : StepDigests()) std::printf("DIGEST %s %016llx\n", mode.c_str(), static_cast<unsigned long long>(digest));
}

TEST(IntTrainer, EveryLevelTrainsToTheSameBits) {
  char self[4096];
  const ssize_t length = readlink("/proc/self/exe", self, sizeof(self) - 1);
  ASSERT_GT(length, 0);
  self[length] = 0;
  std::map<std::string, std::string> by_level;
  for (Isa level : {Isa::kPortable, Isa::kAvx2, Isa::kAvx512}) {
    if (static_cast<int>(level) > static_cast<int>(DetectedIsa())) continue;
    const std::string command = "NANOTUNE_PRINT_STEP_DIGESTS=1 NANOTUNE_ISA=" + std::string(IsaName(level)) + " '" +
                                self + "' --gtest_filter=IntTrainer.DigestsAtTheLevelInUse 2>&1";
    std::unique_ptr<FILE, int (*)(FILE*)> pipe(popen(command.c_str(), "r"), pclose);
    ASSERT_TRUE(pipe);
    std::string out, digests;
    char buffer[4096];
    while (size_t n = fread(buffer, 1, sizeof buffer, pipe.get())) out.append(buffer, n);
    for (size_t at = out.find("DIGEST "); at != std::string::npos; at = out.find("DIGEST ", at + 1)) {
      digests += out.substr(at, out.find('\n', at) - at) + "\n";
    }
    ASSERT_EQ(std::count(digests.begin(), digests.end(), '\n'), 5) << out;  // one per method
    by_level[std::string(IsaName(level))] = digests;
  }
  for (const auto& [level, digests] : by_level) {
    EXPECT_EQ(digests, by_level.at("portable")) << level << " trains to other bits than portable";
  }
  // And the child's digests are this process's (whatever level it runs at).
  std::string here;
  for (const auto& [mode, digest] : StepDigests()) {
    char line[64];
    std::snprintf(line, sizeof(line), "DIGEST %s %016llx\n", mode.c_str(), static_cast<unsigned long long>(digest));
    here += line;
  }
  EXPECT_EQ(here, by_level.at("portable"));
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

// The ReLU passes the error where the value before the rounding to the output's step is
// positive, also where that rounding gives 0 (docs/quant.md, "Backward"): a channel whose
// outputs are all 2^-16 of a step gets the offset gradient of one whose outputs are all a
// whole step (the error into them does not depend on the outputs), a channel just below
// 0 none.
TEST(IntTrainer, APositiveValueThatRoundsToZeroPassesTheError) {
  const nn::ModelSpec spec = testing::SmallSpec();
  struct Gradient {
    std::vector<int64_t> values;
    int exp = 0;
  };
  auto conv1_offset_gradient = [&](int32_t offset0) {
    IntModel model = testing::RandomIntModel(spec, 35);
    Stage& conv = model.stages[2];
    std::fill(conv.weight_master.begin(), conv.weight_master.end(), 0);
    RefreshWeights(conv);  // acc = 0: the value before rounding is the offset
    conv.offset[0] = offset0;
    conv.offset[1] = -1;
    EXPECT_EQ(conv.out_exp - conv.offset_exp, 16);
    EXPECT_EQ(Requantize(conv, 0, 0, conv.in_exp), offset0 >= (1 << 15) ? 1 : 0);
    IntTrainer trainer(&model, spec, {.mode = nn::FineTuneMode::kBiasOnly, .dropout = false});
    const std::span<const int32_t> out = trainer.Forward(RandomImages(model, 3, 7), 3, 0);
    std::vector<int64_t> grad(out.size());
    for (size_t k = 0; k < grad.size(); ++k) grad[k] = (k % 3 == 0 ? 1 : -1) * (int64_t{1} << 30);
    trainer.Backward(grad, -40);
    for (const TrainedTensor& t : trainer.trained()) {
      if (t.stage == 2 && t.role == TensorRole::kOffset) return Gradient{t.gradient, t.gradient_exp};
    }
    ADD_FAILURE() << "conv1's offset does not train";
    return Gradient{};
  };
  const Gradient tiny = conv1_offset_gradient(1);             // rounds to y = 0
  const Gradient step = conv1_offset_gradient(int32_t{1} << 16);  // y = 1
  ASSERT_EQ(tiny.values.size(), 6u);
  ASSERT_EQ(step.values.size(), 6u);
  EXPECT_NE(tiny.values[0], 0);
  EXPECT_EQ(tiny.values[0], step.values[0]);
  EXPECT_EQ(tiny.exp, step.exp);
  EXPECT_EQ(tiny.values[1], 0);
  EXPECT_EQ(step.values[1], 0);
}

TEST(IntTrainer, KeptBytesFollowTheMethod) {
  const nn::ModelSpec spec = testing::SmallSpec();
  IntModel model = testing::RandomIntModel(spec, 33);
  auto kept = [&](nn::FineTuneMode mode) { return IntTrainer(&model, spec, {.mode = mode}).KeptBytesPerFrame(); };
  const Stage& conv1 = model.stages[2];
  const Stage& dropout = model.stages[3];
  // fc: only the fc input (the dropout output).
  EXPECT_EQ(kept(nn::FineTuneMode::kLastLayerOnly), dropout.out_count());
  // bias: conv outputs (masks) and a bit per conv output (positive before rounding:
  // RequantizeConv's relu_pass), pool argmax, no layer inputs (no weight trains).
  auto bits = [](const Stage& conv) { return (conv.out_count() + 7) / 8; };
  const int64_t bias = model.stages[0].out_count() + bits(model.stages[0]) + model.stages[1].out_count() +
                       conv1.out_count() + bits(conv1);
  EXPECT_EQ(kept(nn::FineTuneMode::kBiasOnly), bias);
  // all: + the image, the pool output (conv1's input) and the fc input.
  EXPECT_EQ(kept(nn::FineTuneMode::kAll), bias + model.input_count() + model.stages[1].out_count() + dropout.out_count());
}

}  // namespace
}  // namespace nanotune::quant
