// The integer path's dropout honours the model's ratio: it keeps at the float path's
// rate (both Binomial(n, 1 - p) draws: within 5 standard deviations of n (1 - p), a
// false failure ~6e-7 each), scales kept values by 1 / (1 - p) in fixed point, reads
// the ratio from the float's bits exactly, and a ratio of 0 trains like no dropout.
#include <gtest/gtest.h>

#include <bit>
#include <cmath>
#include <limits>
#include <stdexcept>
#include <vector>

#include "core/nn/internal/simple_layers.h"
#include "quant/int/int_trainer.h"
#include "quant/int/kernels.h"
#include "quant/int_model_file.h"
#include "test/quant/random_int_model.h"
#include "test/quant/step_digests.h"

namespace nanotune::quant {
namespace {

constexpr float kRatios[] = {0.0f, 0.2f, 0.5f, 0.9f};

int32_t Q31(float p) { return DropRatioQ31(std::bit_cast<uint32_t>(p), "d"); }

// Kept fraction of the float path's Dropout layer over `batch` x `features` elements
// and 4 steps.
double FloatKeepRate(float p, int batch, int features) {
  nn::LayerSpec spec{.kind = nn::LayerKind::kDropout, .name = "d", .input = {features, 1, 1},
                     .output = {features, 1, 1}, .dropout_p = p};
  nn::Dropout dropout(spec);
  nn::BatchActivation x(batch, spec.input), y;
  for (int64_t i = 0; i < x.size(); ++i) x.data()[i] = 1.0f;
  int64_t kept = 0, n = 0;
  for (uint64_t step = 0; step < 4; ++step) {
    dropout.Forward(x, &y, {.training = true, .dropout = true, .dropout_seed = 11, .step = step});
    for (int64_t i = 0; i < y.size(); ++i, ++n) kept += y.data()[i] != 0.0f;
  }
  return static_cast<double>(kept) / static_cast<double>(n);
}

double IntKeepRate(float p, int batch, int features) {
  const int32_t drop = Q31(p);
  int64_t kept = 0, n = 0;
  for (uint64_t step = 0; step < 4; ++step) {
    for (int i = 0; i < batch; ++i) {
      for (int f = 0; f < features; ++f, ++n) kept += DropoutKeeps(drop, 11, step, i, f, features);
    }
  }
  return static_cast<double>(kept) / static_cast<double>(n);
}

TEST(IntDropout, KeepsAtTheFloatPathsRate) {
  const int batch = 32, features = 1920, n = 4 * batch * features;
  for (const float p : kRatios) {
    const double keep = 1.0 - p, sigma = std::sqrt(keep * (1.0 - keep) / n);
    const double float_rate = FloatKeepRate(p, batch, features), int_rate = IntKeepRate(p, batch, features);
    if (p == 0.0f) {
      EXPECT_EQ(int_rate, 1.0);
      EXPECT_EQ(float_rate, 1.0);
      continue;
    }
    EXPECT_NEAR(int_rate, keep, 5 * sigma) << "p = " << p;
    EXPECT_NEAR(float_rate, keep, 5 * sigma) << "p = " << p;
    // Two independent draws at the same rate differ by at most 5 sigma sqrt(2).
    EXPECT_NEAR(int_rate, float_rate, 5 * sigma * std::sqrt(2.0)) << "p = " << p;
  }
}

TEST(IntDropout, ScaleIsOneOverTheKeptFraction) {
  for (const float p : kRatios) {
    const DropoutScale s = DropoutScaleOf(Q31(p));
    const double value = s.multiplier * std::ldexp(1.0, s.exp_gain - s.shift);
    const double mantissa = std::ldexp(s.multiplier, -s.shift);
    EXPECT_GT(mantissa, 0.5) << "p = " << p;  // kept uint8 values stay in 0..255
    EXPECT_LE(mantissa, 1.0) << "p = " << p;
    // 15 fraction bits of a mantissa in (1/2, 1]: within 2^-15 of the value, relatively.
    EXPECT_NEAR(value, 1.0 / (1.0 - static_cast<double>(p)), std::ldexp(1.0, -14) / (1.0 - p)) << "p = " << p;
  }
  const DropoutScale half = DropoutScaleOf(Q31(0.5f));  // exact: only the exponent moves
  EXPECT_EQ(half.multiplier, 1);
  EXPECT_EQ(half.shift, 0);
  EXPECT_EQ(half.exp_gain, 1);
}

TEST(IntDropout, RatioBitsConvertExactly) {
  for (const float p : {0.0f, 0.2f, 0.5f, 0.9f, 1e-3f, 1e-30f, std::nextafter(1.0f, 0.0f)}) {
    EXPECT_EQ(Q31(p), static_cast<int32_t>(std::llround(std::ldexp(static_cast<double>(p), 31)))) << p;
  }
  EXPECT_EQ(Q31(-0.0f), 0);
  for (const float bad : {1.0f, -0.1f, 2.0f, std::numeric_limits<float>::quiet_NaN()}) {
    EXPECT_THROW(Q31(bad), std::invalid_argument) << bad;
  }
  try {
    Q31(1.0f);
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("0x3f800000"), std::string::npos) << e.what();
  }
}

// Three steps of `all` on SmallSpec with the given ratio; returns the master copies.
std::vector<int32_t> TrainedParameters(float p, bool dropout) {
  const IntModel model = testing::TrainSteps(nn::FineTuneMode::kAll, 1, nullptr, testing::SmallSpec(p), dropout);
  std::vector<int32_t> all;
  for (const Stage& st : model.stages) {
    all.insert(all.end(), st.weight_master.begin(), st.weight_master.end());
    all.insert(all.end(), st.multiplier.begin(), st.multiplier.end());
    all.insert(all.end(), st.offset.begin(), st.offset.end());
  }
  return all;
}

TEST(IntDropout, RatioZeroTrainsLikeNoDropoutAndEachRatioDiffers) {
  EXPECT_EQ(TrainedParameters(0.0f, true), TrainedParameters(0.5f, false));
  std::vector<std::vector<int32_t>> by_ratio;
  for (const float p : kRatios) by_ratio.push_back(TrainedParameters(p, true));
  for (size_t a = 0; a < by_ratio.size(); ++a) {
    for (size_t b = a + 1; b < by_ratio.size(); ++b) EXPECT_NE(by_ratio[a], by_ratio[b]) << kRatios[a] << " " << kRatios[b];
  }
}

TEST(IntDropout, ModelFileKeepsTheRatio) {
  const nn::ModelSpec spec = testing::SmallSpec(0.2f);
  const IntModel model = testing::RandomIntModel(spec, 4);
  const IntModel back = ParseIntModel(SerializeIntModel(model), "m.ntq");
  for (size_t s = 0; s < model.stages.size(); ++s) {
    EXPECT_EQ(back.stages[s].dropout_drop_q31, model.stages[s].dropout_drop_q31);
  }
  EXPECT_EQ(back.stages[3].kind, StageKind::kDropout);
  EXPECT_EQ(back.stages[3].dropout_drop_q31, Q31(0.2f));
}

}  // namespace
}  // namespace nanotune::quant
