// The integer batches and augmentation (quant/int/batch.h, augment.h) against the float
// path's (core/train/finetune.h, core/data/augmentation.h) on the same simulated frames
// and seeds; the fixed-point conversions and learning rates against their double
// definitions; and FineTuneInt's bits across thread counts and CPU levels.
#include <gtest/gtest.h>
#include <unistd.h>

#include <algorithm>
#include <bit>
#include <cmath>
#include <cstdio>
#include <cstdlib>
#include <map>
#include <memory>
#include <random>
#include <string>

#include "core/data/augmentation.h"
#include "core/nn/onnx_io.h"
#include "core/sim/simulator.h"
#include "core/train/finetune.h"
#include "core/train/trainer.h"
#include "core/util/cpu_isa.h"
#include "core/util/mix64.h"
#include "quant/int/augment.h"
#include "quant/int/batch.h"
#include "quant/int/ieee.h"
#include "quant/int/learning_rates.h"
#include "quant/int/trig.h"
#include "quant/int_finetune.h"
#include "test/quant/random_int_model.h"

namespace nanotune::quant {
namespace {

constexpr double kQ16 = 65536.0;

uint64_t Bits(double v) { return std::bit_cast<uint64_t>(v); }

class IntBatchTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    sim::FlightSpec spec;
    spec.duration_s = 10.0;
    spec.seed = 5;
    flight_ = new data::Flight(sim::SimulateFlight(spec));
  }
  static void TearDownTestSuite() { delete flight_; }

  static train::FineTuneItems Items(data::LabelSetup labels) {
    train::FineTuneOptions options;
    options.labels = labels;
    options.dt_s = 1.0;
    std::vector<int> frames(flight_->samples.size());
    for (size_t k = 0; k < frames.size(); ++k) frames[k] = static_cast<int>(k);
    return train::BuildFineTuneItems(*flight_, frames, options);
  }

  // The float and the integer batch of all items with `seed`.
  struct Both {
    train::FineTuneBatch float_batch;
    BatchQ int_batch;
  };
  static Both Batches(const train::FineTuneItems& items, uint64_t seed, const data::AugmentationOptions& options,
                      int threads = 2) {
    std::vector<int64_t> ids(items.task.size() + items.pairs.size());
    for (size_t k = 0; k < ids.size(); ++k) ids[k] = static_cast<int64_t>(k);
    Both b;
    train::MakeFineTuneBatch(*flight_, items, ids, seed, true, options, &b.float_batch);
    const FineTuneItemsQ items_q = ToItemsQ(items);
    std::vector<cv::Mat> copies;
    MakeBatchQ(FlightFrameSet(*flight_, items_q, &copies), items_q, ids, seed, true, ToAugmentationOptionsQ(options),
               threads, &b.int_batch);
    return b;
  }

  static int MaxPixelDifference(const Both& b) {
    int worst = 0;
    const int64_t pixels = int64_t{data::kFrameHeight} * data::kFrameWidth;
    for (size_t f = 0; f < b.float_batch.frames.size(); ++f) {
      const cv::Mat& m = b.float_batch.frames[f];
      for (int64_t k = 0; k < pixels; ++k) {
        worst = std::max(worst, std::abs(int{m.data[k]} - int{b.int_batch.images[f * pixels + k]}));
      }
    }
    return worst;
  }

  static data::Flight* flight_;
};
data::Flight* IntBatchTest::flight_ = nullptr;

int MaxPoseDifferenceQ16(const geometry::Pose4d& f, const PoseQ16& q) {
  const double d[4] = {f.x * kQ16 - q[0], f.y * kQ16 - q[1], f.z * kQ16 - q[2], f.phi * kQ16 - q[3]};
  double worst = 0;
  for (double v : d) worst = std::max(worst, std::abs(v));
  return static_cast<int>(std::ceil(worst));
}

TEST(IeeeFixed, IsLlroundOfThePowerOfTwoProduct) {
  std::mt19937_64 rng(3);
  std::uniform_real_distribution<double> value(-40000.0, 40000.0);
  for (int k = 0; k < 20000; ++k) {
    double v = value(rng) / (k % 7 == 0 ? 1e6 : 1.0);
    if (k % 11 == 0) v = std::round(v * 2 * kQ16) / (2 * kQ16);  // halves of a unit: the ties
    for (int f : {0, 16, 30}) {
      if (std::abs(std::ldexp(v, f)) >= 0x1p62) continue;
      ASSERT_EQ(FixedFromDoubleBits(Bits(v), f, "v"), std::llround(std::ldexp(v, f))) << v << " at " << f;
    }
  }
  EXPECT_EQ(FixedFromDoubleBits(Bits(-0.0), 16, "v"), 0);
  EXPECT_EQ(FixedFromDoubleBits(Bits(5e-324), 16, "v"), 0);
  EXPECT_THROW(FixedFromDoubleBits(Bits(std::nan("")), 16, "v"), std::invalid_argument);
  EXPECT_THROW(FixedFromDoubleBits(Bits(INFINITY), 16, "v"), std::invalid_argument);
  EXPECT_THROW(FixedFromDoubleBits(Bits(1e300), 16, "v"), std::invalid_argument);
  EXPECT_THROW(Fixed32FromDoubleBits(Bits(40000.0), 16, "x"), std::invalid_argument);
}

TEST(IeeeFixed, BernoulliThresholdIsTheFloatDecision) {
  std::mt19937_64 rng(4);
  for (double p : {0.0, 1e-300, 1e-17, 0.1, 0.5, 0.7, 1.0 - 1e-16, 1.0, 2.0, -0.5}) {
    const uint64_t t = BernoulliThreshold53(Bits(p), "p");
    for (int k = 0; k < 2000; ++k) {
      uint64_t word = rng();
      if (k == 0) word = 0;
      if (k == 1) word = ~uint64_t{0};
      const bool float_decision = static_cast<double>(word >> 11) * 0x1.0p-53 < p;
      ASSERT_EQ((word >> 11) < t, float_decision) << p;
    }
  }
  // At the boundary: p = m 2^-53 exactly (u < p iff u < m) and just above it.
  const uint64_t m = 123456789;
  EXPECT_EQ(BernoulliThreshold53(Bits(std::ldexp(double(m), -53)), "p"), m);
  EXPECT_EQ(BernoulliThreshold53(Bits(std::nextafter(std::ldexp(double(m), -53), 1.0)), "p"), m + 1);
}

TEST(IntAugment, DrawsTheFloatPathsWords) {
  for (uint64_t seed : {0ull, 7ull, 123456789ull}) {
    data::SeededRandom f(seed);
    ItemRandom q(seed);
    for (int k = 0; k < 200; ++k) {
      const uint64_t word = q.Next();
      data::SeededRandom copy = f;
      EXPECT_EQ(word, copy.Next());
      const double u = f.Uniform(0.7, 2.0);
      const double uq = ItemRandom::UniformQ16(word, 45875, 131072) / kQ16;
      EXPECT_NEAR(u, uq, 2.0 / kQ16);
    }
  }
}

// The epoch order and batch seeds are core/util/training_order.h's for both paths; the
// per-item seeds are data::SeededRandom's.
TEST(IntAugment, ItemSeedsAreTheFloatPaths) { EXPECT_EQ(MixSeed(11, 40), data::SeededRandom::DeriveSeed(11, 40)); }

TEST_F(IntBatchTest, FlipsAndReversalsAreTheFloatPathsExactly) {
  // Without photometric changes the frames are the float path's bytes, the targets
  // its Q16 values, and each reversed motion its inverse within 2 Q16 units.
  data::AugmentationOptions options;
  options.photometric = false;
  for (data::LabelSetup labels : {data::LabelSetup::kIdeal, data::LabelSetup::kScNoisy}) {
    const train::FineTuneItems items = Items(labels);
    ASSERT_GT(labels == data::LabelSetup::kIdeal ? items.task.size() : items.pairs.size(), 20u);
    for (uint64_t seed : {1ull, 2ull, 3ull}) {
      const Both b = Batches(items, seed, options);
      ASSERT_EQ(b.int_batch.frames, static_cast<int>(b.float_batch.frames.size()));
      EXPECT_EQ(MaxPixelDifference(b), 0);
      ASSERT_EQ(b.int_batch.task.size(), b.float_batch.task.size());
      for (size_t k = 0; k < b.float_batch.task.size(); ++k) {
        EXPECT_EQ(b.int_batch.task[k].row, b.float_batch.task[k].frame);
        EXPECT_LE(MaxPoseDifferenceQ16(b.float_batch.task[k].target, b.int_batch.task[k].target), 1);
      }
      ASSERT_EQ(b.int_batch.pairs.size(), b.float_batch.pairs.size());
      for (size_t k = 0; k < b.float_batch.pairs.size(); ++k) {
        EXPECT_LE(MaxPoseDifferenceQ16(b.float_batch.pairs[k].odometry_ij, b.int_batch.pairs[k].odometry_ij), 2);
        EXPECT_LE(MaxPoseDifferenceQ16(b.float_batch.pairs[k].subject_motion_ij, b.int_batch.pairs[k].subject_motion_ij),
                  2);
      }
    }
  }
}

TEST_F(IntBatchTest, PhotometricWithoutNoiseIsTheFloatPathsWithinOneLevel) {
  // Every decision is the float path's; the values differ by Q16 roundings, so a pixel
  // moves by at most one gray level (where the two round on either side of a half).
  data::AugmentationOptions options;
  options.photometric_options.noise_sigma_max = 0.0;
  for (double probability : {0.0, 0.5, 1.0}) {
    options.photometric_options.blur_probability = probability;
    options.photometric_options.vignetting_probability = probability;
    const Both b = Batches(Items(data::LabelSetup::kScNoisy), 9, options);
    EXPECT_LE(MaxPixelDifference(b), 1) << "blur and vignetting probability " << probability;
  }
}

TEST_F(IntBatchTest, WithNoiseTheFramesStayTheFloatPathsUpToTheNoise) {
  // The noise is drawn differently (docs: the Irwin-Hall sum against a quantile table),
  // the rest of each frame, and the second frame of a pair, as the float path's.
  data::AugmentationOptions options;
  const Both b = Batches(Items(data::LabelSetup::kScNoisy), 4, options);
  const int64_t pixels = int64_t{data::kFrameHeight} * data::kFrameWidth;
  for (size_t f = 0; f < b.float_batch.frames.size(); ++f) {
    double diff = 0;
    for (int64_t k = 0; k < pixels; ++k) diff += int{b.float_batch.frames[f].data[k]} - int{b.int_batch.images[f * pixels + k]};
    EXPECT_LT(std::abs(diff / pixels), 0.6) << "frame " << f;  // the frame means agree
  }
}

TEST(IntAugment, GainAndContrastStayInTheirRanges) {
  PhotometricOptionsQ o;  // the float defaults
  o.vignetting_threshold53 = 0;
  o.blur_threshold53 = 0;
  o.noise_sigma_max_q16 = 0;
  o.contrast_min_q16 = o.contrast_max_q16 = 1 << 16;
  const std::vector<uint8_t> flat(12 * 16, 100);
  std::vector<uint8_t> out(flat.size());
  int32_t lowest_gain = INT32_MAX, highest_gain = 0, lowest_contrast = INT32_MAX, highest_contrast = 0;
  PhotometricOptionsQ c = o;
  c.contrast_min_q16 = 45875;
  c.contrast_max_q16 = 85197;
  for (uint64_t seed = 0; seed < 2000; ++seed) {
    ItemRandom random(seed);
    const PhotometricDraws d = AugmentPhotometricQ(flat, 12, 16, o, random, seed, out);
    ASSERT_GE(d.gain_q16, o.exposure_gain_min_q16);
    ASSERT_LT(d.gain_q16, o.exposure_gain_max_q16);
    lowest_gain = std::min(lowest_gain, d.gain_q16);
    highest_gain = std::max(highest_gain, d.gain_q16);
    // A flat frame times the gain, rounded (ties up).
    ASSERT_EQ(out[0], std::min<int64_t>(255, (int64_t{100} * d.gain_q16 + 32768) >> 16));
    ItemRandom again(seed);
    const PhotometricDraws dc = AugmentPhotometricQ(flat, 12, 16, c, again, seed, out);
    ASSERT_GE(dc.contrast_q16, c.contrast_min_q16);
    ASSERT_LT(dc.contrast_q16, c.contrast_max_q16);
    lowest_contrast = std::min(lowest_contrast, dc.contrast_q16);
    highest_contrast = std::max(highest_contrast, dc.contrast_q16);
  }
  EXPECT_LT(lowest_gain, 0.71 * kQ16);
  EXPECT_GT(highest_gain, 1.99 * kQ16);
  EXPECT_LT(lowest_contrast, 0.71 * kQ16);
  EXPECT_GT(highest_contrast, 1.29 * kQ16);
}

TEST(IntAugment, ContrastScalesAboutTheFrameMean) {
  PhotometricOptionsQ o;
  o.exposure_gain_min_q16 = o.exposure_gain_max_q16 = 1 << 16;
  o.contrast_min_q16 = o.contrast_max_q16 = 85197;  // 1.3
  o.vignetting_threshold53 = o.blur_threshold53 = 0;
  o.noise_sigma_max_q16 = 0;
  std::vector<uint8_t> frame(8 * 10);
  for (size_t k = 0; k < frame.size(); ++k) frame[k] = k % 2 ? 80 : 120;  // mean 100
  std::vector<uint8_t> out(frame.size());
  ItemRandom random(1);
  AugmentPhotometricQ(frame, 8, 10, o, random, 1, out);
  EXPECT_EQ(out[0], 126);  // 100 + 20 x 1.3 (1.29999...: 25.99997 rounds to 26)
  EXPECT_EQ(out[1], 74);
}

TEST(IntAugment, NoiseHasTheDrawnSigma) {
  PhotometricOptionsQ o;
  o.exposure_gain_min_q16 = o.exposure_gain_max_q16 = 1 << 16;
  o.contrast_min_q16 = o.contrast_max_q16 = 1 << 16;
  o.vignetting_threshold53 = o.blur_threshold53 = 0;
  o.noise_sigma_min_q16 = o.noise_sigma_max_q16 = 4 << 16;
  const int rows = 96, cols = 160;
  const std::vector<uint8_t> flat(rows * cols, 128);
  std::vector<uint8_t> out(flat.size());
  double sum = 0, sum_sq = 0, n = 0;
  int most = 0;
  for (uint64_t seed = 0; seed < 8; ++seed) {
    ItemRandom random(seed);
    AugmentPhotometricQ(flat, rows, cols, o, random, MixSeed(seed, 1), out);
    for (uint8_t v : out) {
      const double d = v - 128.0;
      sum += d;
      sum_sq += d * d;
      n += 1;
      most = std::max(most, std::abs(int{v} - 128));
    }
  }
  const double mean = sum / n, sigma = std::sqrt(sum_sq / n - mean * mean);
  EXPECT_NEAR(mean, 0.0, 0.05);
  // sqrt(16 + 1/12) with the output's rounding; 123k samples: standard error 0.01.
  EXPECT_NEAR(sigma, std::sqrt(16.0 + 1.0 / 12.0), 0.05);
  EXPECT_LE(most, 14);  // truncated at sqrt(12) sigma = 13.9 levels
}

TEST(IntAugment, FlipIsExactAndItsOwnInverse) {
  std::vector<uint8_t> frame(6 * 5);
  for (size_t k = 0; k < frame.size(); ++k) frame[k] = static_cast<uint8_t>(k * 7);
  std::vector<uint8_t> flipped = frame;
  FlipFrameHorizontally(flipped, 6, 5);
  for (int r = 0; r < 6; ++r) {
    for (int c = 0; c < 5; ++c) EXPECT_EQ(flipped[r * 5 + c], frame[r * 5 + 4 - c]);
  }
  FlipFrameHorizontally(flipped, 6, 5);
  EXPECT_EQ(flipped, frame);
  EXPECT_EQ(MirrorPoseQ16({1, 2, 3, 4}), (PoseQ16{1, -2, 3, -4}));
  EXPECT_EQ(MirrorPoseQ16({1, -2, 3, kPiQ16}), (PoseQ16{1, 2, 3, kPiQ16}));  // -pi wraps to pi
}

TEST(IntAugment, ReversalComposesToTheIdentityWithinTwoUnits) {
  std::mt19937_64 rng(8);
  std::uniform_real_distribution<double> metres(-10.0, 10.0), angle(-M_PI, M_PI);
  int worst_twice = 0, worst_float = 0;
  for (int k = 0; k < 20000; ++k) {
    const geometry::Pose4d p{metres(rng), metres(rng), metres(rng), angle(rng)};
    const PoseQ16 q{static_cast<int32_t>(std::llround(p.x * kQ16)), static_cast<int32_t>(std::llround(p.y * kQ16)),
                    static_cast<int32_t>(std::llround(p.z * kQ16)), static_cast<int32_t>(std::llround(p.phi * kQ16))};
    const PoseQ16 inverse = InversePoseQ16(q), twice = InversePoseQ16(inverse);
    for (int a = 0; a < 4; ++a) worst_twice = std::max(worst_twice, std::abs(twice[a] - q[a]));
    EXPECT_EQ(twice[2], q[2]);
    EXPECT_EQ(twice[3], q[3]);
    // Against the float inverse of the Q16 pose.
    const geometry::Pose4d f =
        geometry::Pose4d{q[0] / kQ16, q[1] / kQ16, q[2] / kQ16, q[3] / kQ16}.Inverse();
    worst_float = std::max(worst_float, MaxPoseDifferenceQ16(f, inverse));
  }
  EXPECT_LE(worst_twice, 2);
  EXPECT_LE(worst_float, 1);
}

TEST_F(IntBatchTest, SameSeedSameBytesAtAnyThreadCount) {
  const train::FineTuneItems items = Items(data::LabelSetup::kScNoisy);
  const data::AugmentationOptions options;
  const Both one = Batches(items, 21, options, 1), two = Batches(items, 21, options, 2),
             three = Batches(items, 21, options, 3), other = Batches(items, 22, options, 2);
  EXPECT_EQ(one.int_batch.images, two.int_batch.images);
  EXPECT_EQ(one.int_batch.images, three.int_batch.images);
  EXPECT_NE(one.int_batch.images, other.int_batch.images);
  ASSERT_EQ(one.int_batch.pairs.size(), two.int_batch.pairs.size());
  for (size_t k = 0; k < one.int_batch.pairs.size(); ++k) {
    EXPECT_EQ(one.int_batch.pairs[k].odometry_ij, two.int_batch.pairs[k].odometry_ij);
  }
}

TEST(IntAugment, RefusesWhatTheIntegerPathCannotDo) {
  AugmentationOptionsQ o;
  o.photometric_options.blur_kernel = 4;
  EXPECT_THROW(CheckAugmentationOptions(o), std::invalid_argument);
  o = {};
  o.photometric_options.exposure_gain_max_q16 = 9 << 16;
  EXPECT_THROW(CheckAugmentationOptions(o), std::invalid_argument);
  o = {};
  o.photometric_options.noise_sigma_min_q16 = -1;
  EXPECT_THROW(CheckAugmentationOptions(o), std::invalid_argument);
  EXPECT_NO_THROW(CheckAugmentationOptions(ToAugmentationOptionsQ({})));
}

TEST(IntAugment, IntegerDefaultsAreTheFloatDefaults) {
  const AugmentationOptionsQ q = ToAugmentationOptionsQ({});
  const AugmentationOptionsQ d;
  const PhotometricOptionsQ &a = q.photometric_options, &b = d.photometric_options;
  EXPECT_EQ(a.exposure_gain_min_q16, b.exposure_gain_min_q16);
  EXPECT_EQ(a.exposure_gain_max_q16, b.exposure_gain_max_q16);
  EXPECT_EQ(a.contrast_min_q16, b.contrast_min_q16);
  EXPECT_EQ(a.contrast_max_q16, b.contrast_max_q16);
  EXPECT_EQ(a.noise_sigma_min_q16, b.noise_sigma_min_q16);
  EXPECT_EQ(a.noise_sigma_max_q16, b.noise_sigma_max_q16);
  EXPECT_EQ(a.blur_threshold53, b.blur_threshold53);
  EXPECT_EQ(a.blur_kernel, b.blur_kernel);
  EXPECT_EQ(a.vignetting_threshold53, b.vignetting_threshold53);
  EXPECT_EQ(a.vignetting_strength_max_q16, b.vignetting_strength_max_q16);
  EXPECT_EQ(q.flip_threshold53, d.flip_threshold53);
  EXPECT_EQ(q.reverse_threshold53, d.reverse_threshold53);
}

// The double formula quant/quantizer.cc used until the integer set-up.
double DoubleRate(const Stage& s, TensorRole role, int c, float variance, double lr) {
  const double sigma = std::ldexp(static_cast<double>(s.weight_scale[c]), -s.weight_scale_shift);
  double units = 0;
  switch (role) {
    case TensorRole::kWeight: units = lr / (sigma * std::ldexp(1.0, -kWeightMasterFractionBits)); break;
    case TensorRole::kMultiplier:
      units = lr * sigma / std::sqrt(double{variance} + nn::kBatchNormEps) * std::ldexp(1.0, s.scale_shift);
      break;
    case TensorRole::kOffset: units = lr * std::ldexp(1.0, -s.offset_exp); break;
  }
  return units * 65536.0;
}

TEST(IntLearningRates, AreTheDoubleFormulasRounded) {
  const nn::ModelSpec spec = testing::SmallSpec();
  IntModel model = testing::RandomIntModel(spec, 31);
  IntTrainer trainer(&model, spec, {.mode = nn::FineTuneMode::kAll, .dropout = false, .threads = 1});
  std::mt19937_64 rng(2);
  std::uniform_real_distribution<float> log_variance(-16.0f, 8.0f);
  RunningVarianceBits variances(spec.layers.size());
  std::vector<std::vector<float>> values(spec.layers.size());
  for (const Stage& s : model.stages) {
    if (s.bn_layer < 0) continue;
    for (int c = 0; c < s.out_c; ++c) {
      const float v = c == 0 ? 0.0f : std::exp2(log_variance(rng));
      values[s.bn_layer].push_back(v);
      variances[s.bn_layer].push_back(std::bit_cast<uint32_t>(v));
    }
  }
  int compared = 0;
  for (double lr : {1e-3, 3e-5, 0.1}) {
    const std::vector<LearningRates> rates = AdamLearningRatesQ(trainer, model, variances, Bits(lr));
    ASSERT_EQ(rates.size(), trainer.trained().size());
    for (size_t t = 0; t < rates.size(); ++t) {
      const TrainedTensor& tensor = trainer.trained()[t];
      const Stage& s = model.stages[tensor.stage];
      for (int c = 0; c < s.out_c; ++c) {
        const float v = s.bn_layer >= 0 ? values[s.bn_layer][c] : 1.0f;
        const double reference = DoubleRate(s, tensor.role, c, v, lr);
        EXPECT_NEAR(static_cast<double>(rates[t].per_row_q16[c]), reference, std::max(1.0, reference * 1e-12))
            << "tensor " << t << " channel " << c;
        ++compared;
      }
    }
  }
  EXPECT_GT(compared, 50);
  EXPECT_THROW(AdamLearningRatesQ(trainer, model, variances, Bits(-1e-3)), std::invalid_argument);
  EXPECT_THROW(AdamLearningRatesQ(trainer, model, variances, Bits(0.0)), std::invalid_argument);
}

// FineTuneInt on a short simulated flight with the shipped model: one digest of the
// trained parameters per (method, labels).
std::map<std::string, uint64_t> FineTuneDigests(int threads) {
  sim::FlightSpec spec;
  spec.duration_s = 12.0;
  spec.seed = 3;
  const data::Flight flight = sim::SimulateFlight(spec);
  const nn::Model float_model = nn::ImportOnnx(std::string(NANOTUNE_SOURCE_DIR) + "/models/frontnet_sim.onnx");
  std::vector<int> frames(flight.samples.size());
  for (size_t k = 0; k < frames.size(); ++k) frames[k] = static_cast<int>(k);
  const IntModel start = QuantizeOnFlight(float_model, flight, frames, 16);
  std::map<std::string, uint64_t> digests;
  for (nn::FineTuneMode method : {nn::FineTuneMode::kAll, nn::FineTuneMode::kBiasAndLastLayer}) {
    for (data::LabelSetup labels : {data::LabelSetup::kIdeal, data::LabelSetup::kScNoisy}) {
      train::FineTuneOptions options;
      options.method = method;
      options.labels = labels;
      options.dt_s = 1.0;
      options.epochs = 1;
      options.batch_size = 16;
      options.threads = threads;
      options.progress = false;
      IntModel model = start;
      FineTuneInt(model, float_model, flight, frames, options);
      uint64_t h = 0;
      for (const Stage& s : model.stages) {
        for (int64_t v : s.weight_master) h = MixSeed(h, static_cast<uint64_t>(v));
        for (int64_t v : s.multiplier) h = MixSeed(h, static_cast<uint64_t>(v));
        for (int64_t v : s.offset) h = MixSeed(h, static_cast<uint64_t>(v));
      }
      digests[std::string(nn::ToString(method)) + "/" + std::string(data::ToString(labels))] = h;
    }
  }
  return digests;
}

std::string DigestLines(const std::map<std::string, uint64_t>& digests) {
  std::string lines;
  for (const auto& [name, digest] : digests) {
    char line[96];
    std::snprintf(line, sizeof line, "FTDIGEST %s %016llx\n", name.c_str(), static_cast<unsigned long long>(digest));
    lines += line;
  }
  return lines;
}

TEST(IntFineTune, ShowsProgressOnATerminalOnly) {
  // stderr captured into a file (as in a pipe or a log): no carriage-return lines there.
  sim::FlightSpec spec;
  spec.duration_s = 6.0;
  spec.seed = 3;
  const data::Flight flight = sim::SimulateFlight(spec);
  const nn::Model float_model = nn::ImportOnnx(std::string(NANOTUNE_SOURCE_DIR) + "/models/frontnet_sim.onnx");
  std::vector<int> frames(flight.samples.size());
  for (size_t k = 0; k < frames.size(); ++k) frames[k] = static_cast<int>(k);
  IntModel model = QuantizeOnFlight(float_model, flight, frames, 16);
  train::FineTuneOptions options;
  options.method = nn::FineTuneMode::kBiasOnly;
  options.labels = data::LabelSetup::kIdeal;
  options.epochs = 1;
  options.batch_size = 16;
  options.progress = true;
  ::testing::internal::CaptureStderr();
  const train::FineTuneReport report = FineTuneInt(model, float_model, flight, frames, options);
  EXPECT_EQ(::testing::internal::GetCapturedStderr(), "");
  EXPECT_EQ(report.training.epochs.size(), 1u);
}

// Run by the test below in a child process at one level. Skipped when not asked for.
TEST(IntFineTune, DigestsAtTheLevelInUse) {
  if (std::getenv("NANOTUNE_PRINT_FINETUNE_DIGESTS") == nullptr) GTEST_SKIP() << "run by EveryLevelFineTunesToTheSameBits";
  std::printf("%s", DigestLines(FineTuneDigests(2)).c_str());
}

TEST(IntFineTune, EveryLevelAndThreadCountFineTunesToTheSameBits) {
  char self[4096];
  const ssize_t length = readlink("/proc/self/exe", self, sizeof(self) - 1);
  ASSERT_GT(length, 0);
  self[length] = 0;
  const std::string here = DigestLines(FineTuneDigests(1));
  ASSERT_EQ(std::count(here.begin(), here.end(), '\n'), 4);
  for (Isa level : {Isa::kPortable, Isa::kAvx2, Isa::kAvx512}) {
    if (static_cast<int>(level) > static_cast<int>(DetectedIsa())) continue;
    const std::string command = "NANOTUNE_PRINT_FINETUNE_DIGESTS=1 NANOTUNE_ISA=" + std::string(IsaName(level)) + " '" +
                                self + "' --gtest_filter=IntFineTune.DigestsAtTheLevelInUse 2>&1";
    std::unique_ptr<FILE, int (*)(FILE*)> pipe(popen(command.c_str(), "r"), pclose);
    ASSERT_TRUE(pipe);
    std::string out, digests;
    char buffer[4096];
    while (size_t n = fread(buffer, 1, sizeof buffer, pipe.get())) out.append(buffer, n);
    for (size_t at = out.find("FTDIGEST "); at != std::string::npos; at = out.find("FTDIGEST ", at + 1)) {
      digests += out.substr(at, out.find('\n', at) - at) + "\n";
    }
    EXPECT_EQ(digests, here) << IsaName(level) << " (2 threads) fine-tunes to other bits than 1 thread here:\n" << out;
  }
}

}  // namespace
}  // namespace nanotune::quant
