#include "core/data/augmentation.h"

#include <cmath>

#include <gtest/gtest.h>

#include "core/data/flight.h"
#include "core/geometry/state_consistency.h"

namespace nanotune::data {
namespace {

using geometry::Pose4d;

// A frame with a horizontal gradient and a bright square left of centre, so that a
// flip is visible and no pixel pattern is symmetric.
cv::Mat TestFrame() {
  cv::Mat frame(kFrameHeight, kFrameWidth, CV_8UC1);
  for (int r = 0; r < frame.rows; ++r) {
    for (int c = 0; c < frame.cols; ++c) frame.at<uint8_t>(r, c) = static_cast<uint8_t>(c + r / 4);
  }
  frame(cv::Rect(20, 30, 16, 16)).setTo(250);
  return frame;
}

bool SameBits(const cv::Mat& a, const cv::Mat& b) {
  return a.size() == b.size() && a.type() == b.type() && cv::norm(a, b, cv::NORM_INF) == 0;
}

// A pair built from world poses, so that predictions = labels satisfy eq. 3 exactly.
TrainingPair PerfectPair() {
  const Pose4d d_i{0.0, 0.0, 1.4, 0.3}, d_j{0.5, -0.4, 1.3, -0.2};
  const Pose4d h_i{1.6, 0.4, 1.7, 2.9}, h_j{1.8, 0.1, 1.7, -3.0};
  return TrainingPair{{TestFrame(), d_i.Between(h_i)},
                      {TestFrame(), d_j.Between(h_j)},
                      d_i.Between(d_j),
                      h_i.Between(h_j)};
}

double PairResidual(const TrainingPair& p) {
  return geometry::EvaluateStateConsistency(*p.first.label, *p.second.label, p.odometry_ij,
                                            p.subject_motion_ij)
      .l1;
}

TEST(AugmentationTest, FlipMirrorsPixelsAndLabel) {
  const TrainingFrame frame{TestFrame(), Pose4d{2.0, 0.7, -0.1, 0.4}};
  const TrainingFrame flipped = Flip(frame);
  EXPECT_EQ(flipped.image.at<uint8_t>(5, kFrameWidth - 1 - 3), frame.image.at<uint8_t>(5, 3));
  EXPECT_EQ(flipped.label->x, 2.0);
  EXPECT_EQ(flipped.label->y, -0.7);
  EXPECT_EQ(flipped.label->z, -0.1);
  EXPECT_EQ(flipped.label->phi, -0.4);
}

TEST(AugmentationTest, FlippingTwiceIsTheIdentity) {
  const TrainingPair pair = PerfectPair();
  const TrainingPair twice = Flip(Flip(pair));
  EXPECT_TRUE(SameBits(twice.first.image, pair.first.image));
  EXPECT_TRUE(SameBits(twice.second.image, pair.second.image));
  EXPECT_EQ(twice.first.label->Vector(), pair.first.label->Vector());
  EXPECT_EQ(twice.second.label->Vector(), pair.second.label->Vector());
  EXPECT_EQ(twice.odometry_ij.Vector(), pair.odometry_ij.Vector());
  EXPECT_EQ(twice.subject_motion_ij.Vector(), pair.subject_motion_ij.Vector());
  EXPECT_FALSE(SameBits(Flip(pair).first.image, pair.first.image));
}

TEST(AugmentationTest, FlipAndReversalKeepAPerfectPairConsistent) {
  const TrainingPair pair = PerfectPair();
  ASSERT_LT(PairResidual(pair), 1e-12);
  EXPECT_LT(PairResidual(Flip(pair)), 1e-12);
  EXPECT_LT(PairResidual(Reverse(pair)), 1e-12);
  EXPECT_LT(PairResidual(Reverse(Flip(pair))), 1e-12);
  // Flipping only the labels but not the odometry breaks consistency: the test has teeth.
  TrainingPair half = Flip(pair);
  half.odometry_ij = pair.odometry_ij;
  EXPECT_GT(PairResidual(half), 0.1);
}

TEST(AugmentationTest, ReversalSwapsFramesAndInvertsMotions) {
  TrainingPair pair = PerfectPair();
  pair.second.image = Flip(TrainingFrame{pair.second.image, std::nullopt}).image;
  const TrainingPair reversed = Reverse(pair);
  EXPECT_TRUE(SameBits(reversed.first.image, pair.second.image));
  EXPECT_EQ(reversed.first.label->Vector(), pair.second.label->Vector());
  const Pose4d round_trip = pair.odometry_ij.Compose(reversed.odometry_ij);
  EXPECT_LT(round_trip.Vector().norm(), 1e-12);
  EXPECT_LT(Reverse(reversed).odometry_ij.Between(pair.odometry_ij).Vector().norm(), 1e-12);
}

// Options under which every photometric transform is the identity.
PhotometricOptions Neutral() {
  PhotometricOptions neutral;
  neutral.exposure_gain_min = neutral.exposure_gain_max = 1.0;
  neutral.contrast_min = neutral.contrast_max = 1.0;
  neutral.noise_sigma_min = neutral.noise_sigma_max = 0.0;
  neutral.blur_probability = 0.0;
  neutral.vignetting_probability = 0.0;
  return neutral;
}

TEST(AugmentationTest, NeutralPhotometricOptionsLeaveTheFrameUnchanged) {
  SeededRandom random(3);
  EXPECT_TRUE(SameBits(AugmentPhotometric(TestFrame(), Neutral(), random), TestFrame()));
}

TEST(AugmentationTest, ExposureGainScalesAndSaturates) {
  PhotometricOptions gain_only = Neutral();
  gain_only.exposure_gain_min = gain_only.exposure_gain_max = 2.0;
  SeededRandom random(3);
  const cv::Mat out = AugmentPhotometric(TestFrame(), gain_only, random);
  EXPECT_EQ(out.at<uint8_t>(0, 50), 100);  // 50 * 2
  EXPECT_EQ(out.at<uint8_t>(35, 25), 255);  // 250 * 2 saturates
}

TEST(AugmentationTest, VignettingDarkensTheCorners) {
  PhotometricOptions vignette_only = Neutral();
  vignette_only.vignetting_probability = 1.0;
  vignette_only.vignetting_strength_max = 0.5;
  const cv::Mat flat(kFrameHeight, kFrameWidth, CV_8UC1, cv::Scalar(200));
  SeededRandom random(11);
  const cv::Mat out = AugmentPhotometric(flat, vignette_only, random);
  EXPECT_GE(out.at<uint8_t>(kFrameHeight / 2, kFrameWidth / 2), 199);
  EXPECT_LT(out.at<uint8_t>(0, 0), out.at<uint8_t>(kFrameHeight / 2, kFrameWidth / 2));
  EXPECT_GE(out.at<uint8_t>(0, 0), 100);  // at most 50% darker
}

TEST(AugmentationTest, SameSeedSameBitsDifferentSeedDifferentBits) {
  const AugmentationOptions options;
  const TrainingPair pair = PerfectPair();
  SeededRandom a(42), b(42), c(43);
  const TrainingPair pa = Augment(pair, options, a);
  const TrainingPair pb = Augment(pair, options, b);
  const TrainingPair pc = Augment(pair, options, c);
  EXPECT_TRUE(SameBits(pa.first.image, pb.first.image));
  EXPECT_TRUE(SameBits(pa.second.image, pb.second.image));
  EXPECT_EQ(pa.odometry_ij.Vector(), pb.odometry_ij.Vector());
  EXPECT_FALSE(SameBits(pa.first.image, pc.first.image));
  // Whatever was drawn, the augmented pair is still consistent.
  EXPECT_LT(PairResidual(pa), 1e-12);
  EXPECT_LT(PairResidual(pc), 1e-12);
}

TEST(AugmentationTest, NoiseHasTheRequestedSigma) {
  PhotometricOptions noise_only = Neutral();
  noise_only.noise_sigma_min = noise_only.noise_sigma_max = 10.0;
  const cv::Mat flat(kFrameHeight, kFrameWidth, CV_8UC1, cv::Scalar(128));
  SeededRandom random(5);
  cv::Scalar mean, stddev;
  cv::meanStdDev(AugmentPhotometric(flat, noise_only, random), mean, stddev);
  // 15,360 pixels: standard errors ~0.08 (mean) and ~0.06 (sigma); rounding to integers
  // adds 1/12 to the variance: sqrt(100 + 1/12) = 10.004.
  EXPECT_NEAR(mean[0], 128.0, 0.4);
  EXPECT_NEAR(stddev[0], 10.0, 0.3);
}

TEST(AugmentationTest, BoxBlurAveragesNeighbours) {
  PhotometricOptions blur_only = Neutral();
  blur_only.blur_probability = 1.0;
  cv::Mat frame(kFrameHeight, kFrameWidth, CV_8UC1, cv::Scalar(0));
  frame.at<uint8_t>(40, 40) = 90;
  SeededRandom random(5);
  const cv::Mat out = AugmentPhotometric(frame, blur_only, random);
  // A 3x3 box spreads 90 as 10 over the 9 neighbours.
  EXPECT_EQ(out.at<uint8_t>(39, 41), 10);
  EXPECT_EQ(out.at<uint8_t>(40, 40), 10);
  EXPECT_EQ(out.at<uint8_t>(40, 42), 0);
}

TEST(AugmentationTest, RejectsWrongFrames) {
  SeededRandom random(1);
  EXPECT_THROW(AugmentPhotometric(cv::Mat(), {}, random), std::invalid_argument);
  EXPECT_THROW(AugmentPhotometric(cv::Mat(4, 4, CV_32F), {}, random), std::invalid_argument);
}

TEST(SeededRandomTest, DistributionsHaveTheRightMoments) {
  SeededRandom random(2024);
  const int n = 200000;
  double sum = 0, sum_sq = 0;
  for (int k = 0; k < n; ++k) {
    const double v = random.Normal();
    sum += v;
    sum_sq += v * v;
  }
  // Standard errors: mean 1/sqrt(n) = 0.0022, variance sqrt(2/n) = 0.0032; allow ~5 sigma.
  EXPECT_NEAR(sum / n, 0.0, 0.012);
  EXPECT_NEAR(sum_sq / n, 1.0, 0.016);
  int counts[5] = {0, 0, 0, 0, 0};
  for (int k = 0; k < 50000; ++k) ++counts[random.UniformInt(5)];
  for (int c : counts) EXPECT_NEAR(c, 10000, 500);
  EXPECT_NE(SeededRandom::DeriveSeed(1, 0), SeededRandom::DeriveSeed(1, 1));
  EXPECT_EQ(SeededRandom::DeriveSeed(1, 7), SeededRandom::DeriveSeed(1, 7));
}

}  // namespace
}  // namespace nanotune::data
