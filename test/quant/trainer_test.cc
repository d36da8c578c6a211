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
