// InitModel (PyTorch's default initialisation, seeded) and CheckModelShapes.
#include "core/nn/model.h"

#include <algorithm>
#include <cmath>
#include <cstring>
#include <stdexcept>
#include <tuple>

#include <gmock/gmock.h>
#include <gtest/gtest.h>

namespace nanotune::nn {
namespace {

using ::testing::AllOf;
using ::testing::HasSubstr;

// A plain loop: Eigen's vectorised maxCoeff trips GCC 12's -Wmaybe-uninitialized on AVX-512.
double MaxAbs(const Tensor& t) {
  double m = 0.0;
  for (int64_t i = 0; i < t.size(); ++i) m = std::max(m, std::abs(static_cast<double>(t[i])));
  return m;
}

bool SameBits(const Tensor& a, const Tensor& b) {
  return a.shape() == b.shape() && a.size() == b.size() &&
         (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0);
}

TEST(InitModelTest, SameSeedSameBitsOtherSeedOtherValues) {
  const Model a = InitModel(FrontnetSpec(), 42);
  const Model b = InitModel(FrontnetSpec(), 42);
  const Model c = InitModel(FrontnetSpec(), 43);
  for (size_t i = 0; i < a.layers.size(); ++i) {
    EXPECT_TRUE(SameBits(a.layers[i].weight, b.layers[i].weight));
    EXPECT_TRUE(SameBits(a.layers[i].bias, b.layers[i].bias));
  }
  const int fc = FrontnetSpec().LastLinearIndex();
  EXPECT_FALSE(SameBits(a.layers[fc].weight, c.layers[fc].weight));
}

// The C++ standard fixes the 10,000th output of a default-seeded (5489) mt19937_64:
// 9981545732273789042. With a single 10000 -> 1 Linear layer (bound 1 / sqrt(10000) = 0.01)
// the 10,000th weight is that draw's top 53 bits mapped onto [-0.01, 0.01): this pins
// the sampling to the generator alone, not to any library distribution.
TEST(InitModelTest, DrawsFollowTheStandardGenerator) {
  const ModelSpec spec = ModelSpecBuilder("golden", {10000, 1, 1}).Linear("fc", 1, false).Build();
  const Model model = InitModel(spec, 5489);
  const uint64_t draw = 9981545732273789042ull;
  const double unit = static_cast<double>(draw >> 11) / 9007199254740992.0;  // 2^53
  EXPECT_NEAR(model.layers[0].weight[9999], -0.01 + 0.02 * unit, 1e-9);
}

// Kaiming-uniform with a = sqrt(5): gain = sqrt(2 / (1 + 5)), bound = gain * sqrt(3 / fan_in)
// = 1 / sqrt(fan_in); e.g. features.0: fan_in = 1 * 5 * 5, bound 0.2; fc: 1 / sqrt(1920).
TEST(InitModelTest, WeightsAreUniformWithinPyTorchBounds) {
  const ModelSpec spec = FrontnetSpec();
  const Model model = InitModel(spec, 1);
  EXPECT_NO_THROW(CheckModelShapes(model));
  const struct {
    const char* name;
    double bound;
  } cases[] = {{"features.0", 0.2}, {"features.4", 1.0 / std::sqrt(288.0)}, {"features.19", 1.0 / std::sqrt(1152.0)},
               {"fc", 1.0 / std::sqrt(1920.0)}};
  for (const auto& c : cases) {
    SCOPED_TRACE(c.name);
    const Tensor& w = model.layers[spec.IndexOf(c.name)].weight;
    const double max_abs = MaxAbs(w);
    EXPECT_LE(max_abs, c.bound);
    EXPECT_GT(max_abs, 0.9 * c.bound);  // thousands of draws nearly reach the bound
    // Uniform(-b, b) has mean 0 and variance b^2 / 3.
    const double mean = w.flat().cast<double>().mean();
    const double variance = w.flat().cast<double>().array().square().mean() - mean * mean;
    EXPECT_NEAR(mean, 0.0, 4.0 * c.bound / std::sqrt(3.0 * w.size()));
    EXPECT_NEAR(variance / (c.bound * c.bound / 3.0), 1.0, 0.15);
  }
  const Tensor& fc_bias = model.layers[spec.IndexOf("fc")].bias;
  ASSERT_EQ(fc_bias.shape(), (Shape{4, 1, 1, 1}));
  EXPECT_LE(MaxAbs(fc_bias), 1.0 / std::sqrt(1920.0));
}

TEST(InitModelTest, BatchNormStartsAsIdentity) {
  const ModelSpec spec = FrontnetSpec();
  const Model model = InitModel(spec, 3);
  const LayerParameters& bn = model.layers[spec.IndexOf("features.14")];
  ASSERT_EQ(bn.weight.shape(), (Shape{64, 1, 1, 1}));
  for (int i = 0; i < 64; ++i) {
    EXPECT_EQ(bn.weight[i], 1.0f);
    EXPECT_EQ(bn.bias[i], 0.0f);
    EXPECT_EQ(bn.running_mean[i], 0.0f);
    EXPECT_EQ(bn.running_var[i], 1.0f);
  }
  EXPECT_TRUE(model.layers[spec.IndexOf("features.2")].weight.empty());
  EXPECT_TRUE(model.layers[spec.IndexOf("features.0")].bias.empty());
}

TEST(CheckModelShapesTest, NamesTheFirstBadLayer) {
  Model model = InitModel(FrontnetSpec(), 5);
  model.layers[FrontnetSpec().IndexOf("features.8")].running_var = Tensor({16, 1, 1, 1});
  try {
    CheckModelShapes(model);
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_THAT(e.what(), AllOf(HasSubstr("features.8"), HasSubstr("running_var"), HasSubstr("[32, 1, 1, 1]")));
  }
  Model missing = InitModel(FrontnetSpec(), 5);
  missing.layers.pop_back();
  EXPECT_THROW(CheckModelShapes(missing), std::invalid_argument);
  Model extra_bias = InitModel(FrontnetSpec(), 5);
  extra_bias.layers[0].bias = Tensor({32, 1, 1, 1});
  EXPECT_THROW(CheckModelShapes(extra_bias), std::invalid_argument);
}

TEST(BlendModelsTest, IsTheStraightLineBetweenTwoModels) {
  const Model from = InitModel(FrontnetSpec(), 5), to = InitModel(FrontnetSpec(), 6);
  const Model half = BlendModels(from, to, 0.5);
  int compared = 0;
  for (size_t l = 0; l < half.layers.size(); ++l) {
    const LayerParameters &h = half.layers[l], &a = from.layers[l], &b = to.layers[l];
    for (auto [mid, x, y] : {std::tuple{&h.weight, &a.weight, &b.weight}, std::tuple{&h.bias, &a.bias, &b.bias},
                             std::tuple{&h.running_var, &a.running_var, &b.running_var}}) {
      ASSERT_EQ(mid->shape(), x->shape());
      for (int64_t k = 0; k < mid->size(); ++k, ++compared) {
        ASSERT_NEAR((*mid)[k], 0.5 * ((*x)[k] + (*y)[k]), 1e-7) << "layer " << l << " element " << k;
      }
    }
  }
  EXPECT_GT(compared, 100000);
  // The ends are the models themselves.
  EXPECT_EQ(BlendModels(from, to, 0.0).layers[0].weight[7], from.layers[0].weight[7]);
  EXPECT_EQ(BlendModels(from, to, 1.0).layers[0].weight[7], to.layers[0].weight[7]);
}

TEST(BlendModelsTest, RefusesModelsOfOtherShapesAndANonFiniteShare) {
  const Model a = InitModel(FrontnetSpec(), 5);
  Model other = a;
  other.layers[0].weight = Tensor({1, 1, 1, 1});
  EXPECT_THAT([&] { BlendModels(a, other, 0.5); },
              ::testing::ThrowsMessage<std::invalid_argument>(HasSubstr("layer 0")));
  Model shorter = a;
  shorter.layers.pop_back();
  EXPECT_THROW(BlendModels(a, shorter, 0.5), std::invalid_argument);
  EXPECT_THROW(BlendModels(a, a, std::nan("")), std::invalid_argument);
}

}  // namespace
}  // namespace nanotune::nn
