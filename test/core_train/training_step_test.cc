// One and a few training steps of the real-size network per method: frozen
// parameters stay bit-identical, the kept bytes stay within what the method
// needs, and the result does not depend on the thread count.
#include <map>

#include <gtest/gtest.h>

#include "core/nn/network.h"
#include "core/util/cpu_isa.h"
#include "core/train/pose_loss.h"
#include "core/train/trainer.h"
#include "test/core_train/random_objective_util.h"

namespace nanotune::nn {
// gtest prints a parameter into ctest's test name: the method's name, not its bytes.
void PrintTo(FineTuneMode mode, std::ostream* os) { *os << ToString(mode); }
}  // namespace nanotune::nn

namespace nanotune::train {
namespace {

using nn::BatchNormMode;

std::map<std::string, std::vector<float>> Snapshot(const nn::Model& model) {
  std::map<std::string, std::vector<float>> out;
  for (size_t i = 0; i < model.layers.size(); ++i) {
    const auto& l = model.layers[i];
    const std::string& name = model.spec.layers[i].name;
    auto put = [&](const std::string& key, const nn::Tensor& t) {
      if (!t.empty()) out[name + key] = std::vector<float>(t.data(), t.data() + t.size());
    };
    put(".weight", l.weight);
    put(".bias", l.bias);
    put(".running_mean", l.running_mean);
    put(".running_var", l.running_var);
  }
  return out;
}

TrainResult TrainSteps(nn::Network& network, int frames, int threads, nn::FineTuneMode mode, BatchNormMode bn) {
  network.ConfigureTraining({.mode = mode, .batch_norm = bn, .dropout = true, .dropout_seed = 5});
  RandomObjective objective(frames, 77);
  TrainerOptions options;
  options.epochs = 1;
  options.batch_size = 32;
  options.seed = 3;
  options.threads = threads;
  options.progress = false;
  return Train(network, objective, options);
}

class TrainingStepTest : public ::testing::TestWithParam<nn::FineTuneMode> {};

TEST_P(TrainingStepTest, FrozenParametersAreBitIdenticalAfterAStep) {
  const nn::FineTuneMode mode = GetParam();
  nn::Network network(nn::InitModel(nn::FrontnetSpec(), 2));
  const auto before = Snapshot(network.model());
  TrainSteps(network, 32, 2, mode, BatchNormMode::kRunningStatistics);
  const auto after = Snapshot(network.model());
  const nn::ModelSpec& spec = network.spec();
  for (const auto& [name, values] : before) {
    const std::string layer_name = name.substr(0, name.rfind('.'));
    const int layer = spec.IndexOf(layer_name);
    const bool is_weight = name.ends_with(".weight");
    const bool is_bias = name.ends_with(".bias");
    const bool trained = (is_weight && nn::Trains(mode, spec, layer, nn::ParamRole::kWeight)) ||
                         (is_bias && nn::Trains(mode, spec, layer, nn::ParamRole::kBias));
    if (trained) {
      EXPECT_NE(values, after.at(name)) << name << " should have been updated";
    } else {
      EXPECT_EQ(values, after.at(name)) << name << " should be untouched";
    }
  }
}

// Bytes per frame each method must keep for its backward pass, from the layer
// table of DESIGN.md (fp32 values; masks and indices as bits).
struct KeptBudget {
  double floats;  // tensors the gradients need
  double bits;    // ReLU masks, pool argmax, dropout mask
};

KeptBudget NeededBytes(nn::FineTuneMode mode) {
  // Conv inputs (for weight gradients), in network order. Above the portable level the
  // 3x3 convs keep theirs pixel-major with the 1-pixel zero border that their direct
  // weight-gradient kernels read (Conv2d in core/nn/internal/conv2d.h).
  const bool bordered = ActiveIsa() != Isa::kPortable;
  auto map = [bordered](double c, double h, double w) { return bordered ? c * (h + 2) * (w + 2) : c * h * w; };
  const double conv_inputs =
      1 * 96 * 160 + map(32, 24, 40) + 2 * map(32, 12, 20) + 2 * map(64, 6, 10) + map(128, 3, 5);
  // BN inputs = conv outputs (for gamma gradients). features.1-.3 (BN, ReLU, 2x2
  // max-pool) pass a gradient to one value per pool window, its maximum, and none to
  // the other three; under running statistics that is the only BN input the
  // gradients read, so the first term counts the pool's outputs, not its inputs.
  const double pool_outputs = 32 * 24 * 40;
  const double bn_inputs = pool_outputs + 32 * 12 * 20 * 2 + 64 * 6 * 10 * 2 + 128 * 3 * 5 * 2;
  const double fc_input = 1920;
  const double relu_bits = bn_inputs;             // one bit per ReLU value the gradient passes
  const double pool_bits = pool_outputs * 2;      // 2-bit argmax of each 2x2 window
  const double dropout_bits = 1920;
  const double crossing_bits = (relu_bits + pool_bits + dropout_bits) / 8;
  switch (mode) {
    case nn::FineTuneMode::kAll: return {4 * (conv_inputs + bn_inputs + fc_input), crossing_bits};
    case nn::FineTuneMode::kBatchNormOnly: return {4 * bn_inputs, crossing_bits};
    case nn::FineTuneMode::kLastLayerOnly: return {4 * fc_input, 0};
    case nn::FineTuneMode::kBiasOnly: return {0, crossing_bits};
    case nn::FineTuneMode::kBiasAndLastLayer: return {4 * fc_input, crossing_bits};
  }
  return {};
}

TEST_P(TrainingStepTest, KeptBytesPerFrameAreWithinWhatTheMethodNeeds) {
  const nn::FineTuneMode mode = GetParam();
  nn::Network network(nn::InitModel(nn::FrontnetSpec(), 2));
  const TrainResult result = TrainSteps(network, 32, 2, mode, BatchNormMode::kRunningStatistics);
  const KeptBudget need = NeededBytes(mode);
  // Allowance: per batch, each packed row may end in a partly used 64-bit word, and
  // each BN channel keeps its mean and 1/std (2 floats) for the whole batch.
  const double channels = 32 + 32 * 2 + 64 * 2 + 128 * 2;
  const double allowance = ((channels + 32 + 1) * 8 + channels * 8) / 32.0;
  const double bound = need.floats + need.bits + (need.bits > 0 ? allowance : 0);
  EXPECT_LE(result.kept_bytes_per_frame, bound) << nn::ToString(mode);
  EXPECT_GE(result.kept_bytes_per_frame, need.floats + need.bits) << nn::ToString(mode);
}

TEST_P(TrainingStepTest, SameSeedSameBitsWithOneOrTwoThreads) {
  const nn::FineTuneMode mode = GetParam();
  for (BatchNormMode bn : {BatchNormMode::kRunningStatistics, BatchNormMode::kBatchStatistics}) {
    nn::Network one(nn::InitModel(nn::FrontnetSpec(), 4));
    nn::Network two(nn::InitModel(nn::FrontnetSpec(), 4));
    const TrainResult r1 = TrainSteps(one, 70, 1, mode, bn);  // 3 batches, the last one short
    const TrainResult r2 = TrainSteps(two, 70, 2, mode, bn);
    EXPECT_EQ(Snapshot(one.model()), Snapshot(two.model())) << nn::ToString(mode);
    EXPECT_EQ(r1.epochs[0].loss, r2.epochs[0].loss);
  }
}

INSTANTIATE_TEST_SUITE_P(AllMethods, TrainingStepTest, ::testing::ValuesIn(nn::AllFineTuneModes()),
                         [](const auto& info) { return std::string(ToString(info.param)); });

}  // namespace
}  // namespace nanotune::train
