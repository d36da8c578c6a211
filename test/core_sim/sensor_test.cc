// The camera models: the sim camera is ideal; the field camera has vignetting,
// noise, motion blur and auto-exposure.

#include <cmath>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "core/data/flight.h"
#include "core/sim/sensor.h"

namespace nanotune::sim {
namespace {

TEST(SimSensorTest, SimCameraIsIdealGammaAndQuantisation) {
  const Sensor sensor(SensorModelFor(Domain::kSim), data::kFrameSize, 0);
  const cv::Mat radiance(data::kFrameSize, CV_32F, cv::Scalar(0.25f));
  cv::Mat image;
  sensor.Expose(radiance, 1.0f, {}, 1, &image);
  // 255 * 0.25^(1 / 2.2) = 255 * 0.5325 = 135.8 -> 136 everywhere: no noise, no vignetting.
  double min, max;
  cv::minMaxLoc(image, &min, &max);
  EXPECT_EQ(min, 136);
  EXPECT_EQ(max, 136);
}

TEST(SimSensorTest, FieldCameraHasVignettingAndNoise) {
  const Sensor sensor(SensorModelFor(Domain::kField), data::kFrameSize, 3);
  const cv::Mat radiance(data::kFrameSize, CV_32F, cv::Scalar(0.25f));
  cv::Mat image;
  sensor.Expose(radiance, 1.0f, {}, 1, &image);
  const double centre = cv::mean(image(cv::Rect(70, 40, 20, 16)))[0];
  const double corner = cv::mean(image(cv::Rect(0, 0, 10, 6)))[0];
  // Linear darkening 1 - 0.5 r^2 near r = 1, seen through gamma 1.8: ~0.7x.
  EXPECT_LT(corner, 0.8 * centre);
  cv::Scalar mean, stddev;
  cv::meanStdDev(image(cv::Rect(70, 40, 20, 16)), mean, stddev);
  EXPECT_GT(stddev[0], 1.5);
  // Another frame has other noise; the fixed pattern stays.
  cv::Mat again;
  sensor.Expose(radiance, 1.0f, {}, 2, &again);
  EXPECT_GT(cv::countNonZero(image != again), 5000);
}

TEST(SimSensorTest, HorizontalMotionBlursAVerticalEdge) {
  SensorModel model = SensorModelFor(Domain::kSim);
  model.motion_blur = true;
  const Sensor sensor(model, data::kFrameSize, 0);
  cv::Mat radiance(data::kFrameSize, CV_32F, cv::Scalar(0.05f));
  radiance(cv::Rect(80, 0, 80, 96)).setTo(0.5f);
  cv::Mat sharp, blurred;
  sensor.Expose(radiance, 1.0f, {}, 1, &sharp);
  // 1000 px/s during the 10 ms exposure (exposure 1): a 10 px smear.
  sensor.Expose(radiance, 1.0f, ImageMotion{1000.0f, 0.0f}, 1, &blurred);
  EXPECT_EQ(sharp.at<uint8_t>(48, 76), sharp.at<uint8_t>(48, 10));
  EXPECT_GT(blurred.at<uint8_t>(48, 77), blurred.at<uint8_t>(48, 10) + 20);
  EXPECT_LT(blurred.at<uint8_t>(48, 81), blurred.at<uint8_t>(48, 150) - 20);
}

TEST(SimSensorTest, AutoExposureConvergesToTheTarget) {
  const SensorModel model = SensorModelFor(Domain::kField);
  float exposure = 4.0f;
  for (int i = 0; i < 30; ++i) exposure = NextExposure(exposure, 0.5f, model);
  EXPECT_NEAR(exposure, model.ae_target / 0.5f, 1e-4f);  // exposure * metered = target
}

}  // namespace
}  // namespace nanotune::sim
