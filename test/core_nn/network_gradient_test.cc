// The whole network, for every fine-tuning method and both batch-norm semantics:
// gradients of the trained parameters against finite differences of the
// double-precision reference, and nothing computed for frozen ones.
#include <set>

#include <gtest/gtest.h>

#include "core/nn/network.h"
#include "test/core_nn/test_util.h"

namespace nanotune::nn {
namespace {

using nn::FineTuneMode;

// Frontnet's layer sequence on a small input, so the reference stays quick.
ModelSpec MiniFrontnet() {
  ModelSpecBuilder b("mini_frontnet", {1, 20, 28});
  b.Conv2d("features.0", 4, 5, 2, 2, false).BatchNorm2d("features.1").ReLU("features.2");
  b.MaxPool2d("features.3", 2, 2);
  b.Conv2d("features.4", 6, 3, 2, 1, false).BatchNorm2d("features.5").ReLU("features.6");
  b.Conv2d("features.7", 6, 3, 1, 1, false).BatchNorm2d("features.8").ReLU("features.9");
  b.Flatten("flatten").Dropout("dropout", 0.5f).Linear("fc", 4, true);
  return b.Build();
}

// Parameter names each method trains, from the paper's definitions.
std::set<std::string> ExpectedTrained(FineTuneMode mode) {
  const std::set<std::string> bn = {"features.1.weight", "features.1.bias", "features.5.weight",
                                    "features.5.bias",   "features.8.weight", "features.8.bias"};
  const std::set<std::string> biases = {"features.1.bias", "features.5.bias", "features.8.bias", "fc.bias"};
  switch (mode) {
    case FineTuneMode::kAll: {
      std::set<std::string> all = bn;
      for (auto name : {"features.0.weight", "features.4.weight", "features.7.weight", "fc.weight", "fc.bias"}) {
        all.insert(name);
      }
      return all;
    }
    case FineTuneMode::kBatchNormOnly: return bn;
    case FineTuneMode::kLastLayerOnly: return {"fc.weight", "fc.bias"};
    case FineTuneMode::kBiasOnly: return biases;
    case FineTuneMode::kBiasAndLastLayer: {
      std::set<std::string> s = biases;
      s.insert("fc.weight");
      return s;
    }
  }
  return {};
}

struct NetworkCase {
  FineTuneMode mode;
  BatchNormMode bn;
};
std::string NetworkCaseName(const NetworkCase& c) {
  return std::string(ToString(c.mode)) + (c.bn == BatchNormMode::kBatchStatistics ? "_batch_stats" : "_running_stats");
}
void PrintTo(const NetworkCase& c, std::ostream* os) { *os << NetworkCaseName(c); }  // in ctest's names

class NetworkGradientTest : public ::testing::TestWithParam<NetworkCase> {};

TEST_P(NetworkGradientTest, TrainedGradientsMatchFiniteDifferences) {
  const auto [mode, bn] = GetParam();
  const ModelSpec spec = MiniFrontnet();
  const Model model = test_ref::RandomModel(spec, 3);
  const std::vector<test_ref::DLayer> before = test_ref::ToDouble(model);
  Network network(model);
  network.set_threads(2);
  network.ConfigureTraining({.mode = mode, .batch_norm = bn, .dropout = false});
  const int batch = 3;
  const Tensor images = test_ref::RandomTensor(Shape{batch, 1, 20, 28}, 8);
  const Tensor out = network.TrainingForward(images, 0);
  const std::vector<double> r = test_ref::RandomVector(out.size(), 13);
  network.Backward(test_ref::ToFloatTensor(r, out.shape()));

  std::vector<test_ref::DLayer> p = before;
  const test_ref::DTensor x = test_ref::ToDTensor(images);
  const bool batch_stats = bn == BatchNormMode::kBatchStatistics;
  const test_ref::DTensor y_ref = test_ref::NetworkForward(spec, p, x, batch_stats);
  for (int64_t i = 0; i < out.size(); ++i) ASSERT_NEAR(out[i], y_ref.v[i], 1e-4);

  auto loss = [&]() { return test_ref::Dot(test_ref::NetworkForward(spec, p, x, batch_stats), r); };
  std::set<std::string> trained;
  for (const TrainedParameter& param : network.TrainedParameters()) {
    trained.insert(param.name);
    const std::string layer_name = param.name.substr(0, param.name.rfind('.'));
    const int layer = spec.IndexOf(layer_name);
    ASSERT_GE(layer, 0) << param.name;
    std::vector<double>& values =
        param.name.ends_with(".weight") ? p[layer].weight : p[layer].bias;
    ASSERT_EQ(static_cast<int64_t>(values.size()), param.grad->size()) << param.name;
    const int64_t stride = std::max<int64_t>(1, param.grad->size() / 12);  // about 12 entries each
    for (int64_t i = 0; i < param.grad->size(); i += stride) {
      const double fd = test_ref::CentralDifference(&values[i], 1e-6, loss);
      EXPECT_NEAR((*param.grad)[i], fd, test_ref::GradientTolerance(fd)) << param.name << "[" << i << "]";
    }
  }
  EXPECT_EQ(trained, ExpectedTrained(mode));
}

std::vector<NetworkCase> NetworkCases() {
  std::vector<NetworkCase> cases;
  for (FineTuneMode mode : nn::AllFineTuneModes()) {
    for (BatchNormMode bn : {BatchNormMode::kRunningStatistics, BatchNormMode::kBatchStatistics}) {
      cases.push_back({mode, bn});
    }
  }
  return cases;
}

INSTANTIATE_TEST_SUITE_P(AllMethods, NetworkGradientTest, ::testing::ValuesIn(NetworkCases()),
                         [](const auto& info) { return NetworkCaseName(info.param); });

TEST(FrontnetGradientTest, RealShapesAllMethodSpotCheck) {
  // The full-size network, a few entries per trained tensor (the reference is slow).
  const ModelSpec spec = FrontnetSpec();
  const Model model = test_ref::RandomModel(spec, 4);
  Network network(model);
  network.set_threads(2);
  network.ConfigureTraining({.mode = FineTuneMode::kAll, .batch_norm = BatchNormMode::kRunningStatistics,
                             .dropout = false});
  const Tensor images = test_ref::RandomTensor(Shape{2, 1, 96, 160}, 6);
  const Tensor out = network.TrainingForward(images, 0);
  const std::vector<double> r = test_ref::RandomVector(out.size(), 17);
  network.Backward(test_ref::ToFloatTensor(r, out.shape()));
  std::vector<test_ref::DLayer> p = test_ref::ToDouble(model);
  const test_ref::DTensor x = test_ref::ToDTensor(images);
  auto loss = [&]() { return test_ref::Dot(test_ref::NetworkForward(spec, p, x, false), r); };
  int checked = 0;
  for (const TrainedParameter& param : network.TrainedParameters()) {
    const int layer = spec.IndexOf(param.name.substr(0, param.name.rfind('.')));
    std::vector<double>& values = param.name.ends_with(".weight") ? p[layer].weight : p[layer].bias;
    const int64_t i = (param.grad->size() * 7) / 11;  // an arbitrary interior entry
    const double fd = test_ref::CentralDifference(&values[i], 1e-5, loss);
    EXPECT_NEAR((*param.grad)[i], fd, 5e-3 * std::max(1.0, std::abs(fd)) + 1e-3) << param.name;
    ++checked;
  }
  EXPECT_EQ(checked, 7 + 2 * 7 + 2);  // 7 conv weights, 7 BN gamma and beta, fc weight and bias
}

}  // namespace
}  // namespace nanotune::nn
