// The `sim2real` domain: each sim-to-real cause does what docs/simulator.md says
// (lens distortion, vignetting, flicker banding, mounting tilt, odometry drift), the
// domain's name parses, a cause switched off takes the field camera's value, and a
// seed gives the same bits.

#include <cmath>
#include <string>
#include <vector>

#include <gtest/gtest.h>
#include <opencv2/core.hpp>

#include "core/data/flight.h"
#include "core/sim/camera.h"
#include "core/sim/domain.h"
#include "core/sim/odometry.h"
#include "core/sim/random.h"
#include "core/sim/sensor.h"
#include "core/sim/simulator.h"

namespace nanotune::sim {
namespace {

TEST(Sim2RealTest, TheDomainNameParses) {
  EXPECT_EQ(ParseDomain("sim2real"), Domain::kSim2Real);
  EXPECT_EQ(DomainName(Domain::kSim2Real), "sim2real");
  EXPECT_EQ(WorldDomain(Domain::kSim2Real), Domain::kField);
  EXPECT_EQ(WorldDomain(Domain::kSim), Domain::kSim);
  try {
    ParseDomain("sim2reel");
    FAIL() << "an unknown domain must throw";
  } catch (const std::invalid_argument& error) {
    EXPECT_NE(std::string(error.what()).find("sim2reel"), std::string::npos);
  }
}

TEST(Sim2RealTest, EachCauseSwitchesOffToTheFieldValue) {
  const Sim2RealParams defaults = Sim2RealParams::Defaults();
  const Sim2RealParams field;  // the members' own defaults are the field camera's
  for (const std::string& cause : Sim2RealParams::Causes()) {
    SCOPED_TRACE(cause);
    const Sim2RealParams off = defaults.Without(cause);
    int changed = 0;
    const auto before = defaults.Values(), after = off.Values(), reference = field.Values();
    for (size_t i = 0; i < before.size(); ++i) {
      if (after[i].second != before[i].second) {
        ++changed;
        EXPECT_EQ(after[i].second, reference[i].second) << after[i].first;
      }
    }
    EXPECT_GT(changed, 0) << "switching the cause off changed nothing";
  }
  EXPECT_THROW(defaults.Without("weather"), std::invalid_argument);
  Sim2RealParams p;
  EXPECT_THROW(p.Set("no_such_parameter", 1.0), std::invalid_argument);
  EXPECT_THROW(p.Set("extra_clutter", 2.5), std::invalid_argument);
  p.Set("k1", -0.05);
  EXPECT_EQ(p.k1, -0.05);
  EXPECT_THROW(p.Set("k1", std::nan("")), std::invalid_argument);
  EXPECT_NO_THROW(defaults.Validate());
  for (const char* name : {"focal_scale", "corner_illumination", "read_noise_dn", "flicker_depth", "extra_clutter"}) {
    Sim2RealParams bad = defaults;
    bad.Set(name, -1.0);
    try {
      bad.Validate();
      FAIL() << name << " = -1 must be refused";
    } catch (const std::invalid_argument& error) {
      EXPECT_NE(std::string(error.what()).find(name), std::string::npos) << error.what();
    }
  }

  // With every camera cause off, the sim2real camera is the field camera.
  Sim2RealParams all_off = defaults;
  for (const std::string& cause : Sim2RealParams::Causes()) all_off = all_off.Without(cause);
  const SensorModel a = Sim2RealSensorModel(all_off), b = SensorModelFor(Domain::kField);
  EXPECT_EQ(a.vignetting, b.vignetting);
  EXPECT_EQ(a.ae_target, b.ae_target);
  EXPECT_EQ(a.ae_jitter, b.ae_jitter);
  EXPECT_EQ(a.gamma, b.gamma);
  EXPECT_EQ(a.black_level, b.black_level);
  EXPECT_EQ(a.read_noise_dn, b.read_noise_dn);
  EXPECT_EQ(a.row_noise_dn, b.row_noise_dn);
  EXPECT_EQ(a.exposure_time_max_s, b.exposure_time_max_s);
  EXPECT_EQ(a.lens_blur_sigma_px, b.lens_blur_sigma_px);
  EXPECT_EQ(a.flicker_depth, 0.0f);
}

TEST(Sim2RealTest, BarrelDistortionMovesOffCentrePointsInward) {
  const PinholeCamera camera;
  const Eigen::Vector3d point(2.0, -1.2, 0.4);  // right of and above the axis
  const Eigen::Vector2d pinhole = *camera.Project(point);
  // Normalised coordinates a = 0.6, b = -0.2: r^2 = 0.4.
  LensModel barrel;
  barrel.k1 = -0.1;
  barrel.k2 = 0.01;
  const Eigen::Vector2d inward = *ProjectThroughLens(camera, barrel, point);
  const double factor = 1.0 - 0.1 * 0.4 + 0.01 * 0.16;  // 0.9616
  EXPECT_NEAR(inward.x() - 80.0, factor * (pinhole.x() - 80.0), 1e-9);
  EXPECT_NEAR(inward.y() - 48.0, factor * (pinhole.y() - 48.0), 1e-9);
  EXPECT_LT(inward.x(), pinhole.x());
  LensModel pincushion;
  pincushion.k1 = 0.1;
  EXPECT_GT(ProjectThroughLens(camera, pincushion, point)->x(), pinhole.x());
  // The principal point and the focal length move and scale the image.
  LensModel shifted;
  shifted.principal_dx_px = 3.0;
  shifted.principal_dy_px = -5.0;
  shifted.focal_scale = 0.9;
  const Eigen::Vector2d moved = *ProjectThroughLens(camera, shifted, point);
  EXPECT_NEAR(moved.x(), 83.0 + 0.9 * (pinhole.x() - 80.0), 1e-9);
  EXPECT_NEAR(moved.y(), 43.0 + 0.9 * (pinhole.y() - 48.0), 1e-9);
}

TEST(Sim2RealTest, TheLensWarpSamplesEachPixelsRay) {
  const PinholeCamera camera;
  LensModel lens;
  lens.k1 = -0.08;
  lens.k2 = 0.01;
  lens.principal_dx_px = 2.0;
  lens.principal_dy_px = -16.0;
  const LensWarp warp(camera, lens);
  const PinholeCamera& render = warp.render_camera();
  ASSERT_GT(render.width, camera.width);  // barrel: the lens sees more than the pinhole
  ASSERT_GT(render.height, camera.height);
  // A render whose pixels hold their own ray's normalised coordinates (linear, so
  // bilinear sampling is exact): after the warp, each lens pixel holds the ray it sees.
  cv::Mat ray_a(render.height, render.width, CV_32F), ray_b(ray_a.size(), CV_32F);
  for (int r = 0; r < render.height; ++r) {
    for (int c = 0; c < render.width; ++c) {
      const Eigen::Vector3d ray = render.PixelRay(c, r);
      ray_a.at<float>(r, c) = static_cast<float>(-ray.y());
      ray_b.at<float>(r, c) = static_cast<float>(-ray.z());
    }
  }
  cv::Mat a, b;
  warp.Apply(ray_a, &a);
  warp.Apply(ray_b, &b);
  ASSERT_EQ(a.size(), data::kFrameSize);
  double worst = 0.0;
  for (int r = 0; r < camera.height; r += 5) {
    for (int c = 0; c < camera.width; c += 7) {
      const Eigen::Vector3d point(1.0, -a.at<float>(r, c), -b.at<float>(r, c));
      const Eigen::Vector2d pixel = *ProjectThroughLens(camera, lens, point);
      worst = std::max(worst, (pixel - Eigen::Vector2d(c + 0.5, r + 0.5)).norm());
    }
  }
  // OpenCV's remap interpolates on a 1/32-pixel grid: up to ~0.02 px off.
  EXPECT_LT(worst, 0.05);
  // A distortion that folds over inside the image is refused.
  LensModel folding;
  folding.k1 = -0.3;
  EXPECT_THROW(LensWarp(camera, folding), std::invalid_argument);
}

// A camera with only the effect under test: linear response, no noise or blur.
SensorModel Bare() {
  SensorModel model = SensorModelFor(Domain::kSim);
  model.gamma = 1.0f;
  model.black_level = 0.0f;
  return model;
}

TEST(Sim2RealTest, VignettingDarkensTheCornersByTheStatedFactor) {
  SensorModel model = Bare();
  model.vignetting = static_cast<float>(1.0 - Sim2RealParams::Defaults().corner_illumination);
  const Sensor sensor(model, data::kFrameSize, 0);
  cv::Mat image;
  sensor.Expose(cv::Mat(data::kFrameSize, CV_32F, cv::Scalar(0.8f)), 1.0f, {}, 1, &image);
  const double centre = image.at<uint8_t>(48, 80);
  // Pixel (0, 0)'s centre is at 98.5% of the corner's squared radius.
  const double r2 = (79.5 * 79.5 + 47.5 * 47.5) / (80.0 * 80.0 + 48.0 * 48.0);
  const double expected = 1.0 - (1.0 - Sim2RealParams::Defaults().corner_illumination) * r2;
  EXPECT_NEAR(image.at<uint8_t>(0, 0) / centre, expected, 0.01);
  EXPECT_NEAR(image.at<uint8_t>(95, 159) / centre, expected, 0.01);
  EXPECT_LT(image.at<uint8_t>(0, 0) / centre, 0.4);
}

TEST(Sim2RealTest, FlickerBandsAreRowCorrelatedAndVanishAtAWholePeriod) {
  SensorModel model = Bare();
  model.flicker_depth = 0.15f;
  model.flicker_hz = 100.0f;
  model.banding_period_rows = 50.0f;
  // 15 ms: 1.5 flicker periods, |sinc| = |sin(1.5 pi)| / (1.5 pi) = 0.2122.
  EXPECT_NEAR(FlickerBandAmplitude(model, 0.015f), 0.15 * 0.2122, 1e-4);
  EXPECT_NEAR(FlickerBandAmplitude(model, 0.010f), 0.0, 1e-6);  // a whole period cancels
  const Sensor sensor(model, data::kFrameSize, 0);
  const cv::Mat radiance(data::kFrameSize, CV_32F, cv::Scalar(0.6f));
  cv::Mat banded, flat;
  sensor.Expose(radiance, 1.5f, {}, 7, &banded);  // 1.5 x 10 ms
  sensor.Expose(radiance, 1.0f, {}, 7, &flat);    // 10 ms
  // Every row is uniform; the rows' means follow a sine of amplitude 3.2% of the level,
  // 0.6 x 1.5 x 255 = 230 DN.
  std::vector<double> row_means;
  for (int r = 0; r < data::kFrameSize.height; ++r) {
    cv::Scalar mean, stddev;
    cv::meanStdDev(banded.row(r), mean, stddev);
    EXPECT_LT(stddev[0], 0.01) << "row " << r;
    row_means.push_back(mean[0]);
  }
  const auto [lo, hi] = std::minmax_element(row_means.begin(), row_means.end());
  EXPECT_NEAR(*hi - *lo, 2.0 * 0.0318 * 0.9 * 255.0, 1.5);
  // Rows a period apart match; rows half a period apart are on opposite sides.
  for (int r = 0; r + 50 < data::kFrameSize.height; r += 9) EXPECT_NEAR(row_means[r], row_means[r + 50], 1.0);
  double min_flat, max_flat;
  cv::minMaxLoc(flat, &min_flat, &max_flat);
  EXPECT_LE(max_flat - min_flat, 1.0);
}

// A short sim2real flight with every cause off but the one(s) a test keeps.
FlightSpec BareSim2Real(uint64_t seed) {
  FlightSpec spec;
  spec.domain = Domain::kSim2Real;
  spec.subject = 1;
  spec.duration_s = 2.0;
  spec.rate_hz = 4.0;
  spec.seed = seed;
  Sim2RealParams p = Sim2RealParams::Defaults();
  for (const std::string& cause : Sim2RealParams::Causes()) p = p.Without(cause);
  p.read_noise_dn = p.row_noise_dn = 0.0;  // no noise at all, so images compare exactly
  p.ae_jitter = 0.0;
  spec.sim2real = p;
  return spec;
}

TEST(Sim2RealTest, AMountingTiltMovesTheImage) {
  FlightSpec level = BareSim2Real(3);
  FlightSpec tilted = level;
  tilted.sim2real.mount_pitch_rad = 0.1;  // nose down: the scene moves up by f tan(0.1) = 8 px
  const data::Flight a = SimulateFlight(level), b = SimulateFlight(tilted);
  for (size_t k : {0u, 4u}) {
    cv::Mat la, lb;
    a.samples[k].image.convertTo(la, CV_32F);
    b.samples[k].image.convertTo(lb, CV_32F);
    // The vertical shift that best maps the level frame's middle onto the tilted one.
    int best_shift = 0;
    double best = 1e300;
    for (int shift = -14; shift <= 14; ++shift) {
      const double ssd = cv::norm(la(cv::Rect(20, 30, 120, 36)), lb(cv::Rect(20, 30 + shift, 120, 36)), cv::NORM_L2SQR);
      if (ssd < best) {
        best = ssd;
        best_shift = shift;
      }
    }
    EXPECT_NEAR(best_shift, -8, 1) << "frame " << k;
  }
}

TEST(Sim2RealTest, TheSameSeedGivesTheSameBits) {
  FlightSpec spec;
  spec.domain = Domain::kSim2Real;
  spec.subject = 2;
  spec.duration_s = 2.0;
  spec.seed = 11;
  spec.threads = 1;
  const data::Flight one = SimulateFlight(spec);
  spec.threads = 2;
  const data::Flight two = SimulateFlight(spec);
  ASSERT_EQ(one.samples.size(), two.samples.size());
  for (size_t i = 0; i < one.samples.size(); ++i) {
    ASSERT_EQ(cv::countNonZero(one.samples[i].image != two.samples[i].image), 0) << "frame " << i;
    ASSERT_EQ(one.samples[i].odometry.Vector(), two.samples[i].odometry.Vector());
  }
  EXPECT_EQ(one.name, "sim2real_subject2_seed11");
  // The field flight of the same seed has the same labels (the same world and motion)
  // but other frames.
  spec.domain = Domain::kField;
  const data::Flight field = SimulateFlight(spec);
  EXPECT_EQ(field.samples[3].label->Vector(), one.samples[3].label->Vector());
  EXPECT_GT(cv::countNonZero(field.samples[3].image != one.samples[3].image), 5000);
}

TEST(Sim2RealTest, FlowScaleErrorAndGyroBiasDriftAsStated) {
  // A drone flying 0.5 m/s along x for 100 s: a 3% scale error is 3% of the distance
  // flown, a gyro bias integrates to bias x t.
  data::Flight flight;
  for (int i = 0; i <= 400; ++i) {
    data::Sample sample;
    sample.utime = 1'000'000 + i * 250'000;
    sample.drone_truth = geometry::Pose4d{0.125 * i, 1.0, 1.4, 0.0};
    flight.samples.push_back(sample);
  }
  OdometryNoise systematic = OdometryNoise::Perfect();
  systematic.flow_scale_error = 0.03;
  systematic.yaw_bias_rad_s = 0.0005;
  ApplyOdometryNoise(&flight, systematic, 1);
  EXPECT_NEAR(flight.samples.back().odometry.x - 50.0, 0.03 * 50.0, 1e-9);
  EXPECT_NEAR(flight.samples.back().odometry.y, 1.0, 1e-12);
  EXPECT_NEAR(flight.samples.back().odometry.phi, 0.0005 * 100.0, 1e-9);
  EXPECT_NEAR(flight.samples[200].odometry.phi, 0.0005 * 50.0, 1e-9);

  // With the random walks on top: the mean error is the bias, the variance grows as
  // sigma^2 t (over 400 seeds, at 25 s and 100 s).
  OdometryNoise both = systematic;
  both.yaw_random_walk = 0.009;
  std::vector<double> at_25, at_100;
  for (uint64_t seed = 0; seed < 400; ++seed) {
    ApplyOdometryNoise(&flight, both, seed);
    at_25.push_back(flight.samples[100].odometry.phi);
    at_100.push_back(flight.samples[400].odometry.phi);
  }
  auto mean_and_variance = [](const std::vector<double>& v) {
    double mean = 0.0, square = 0.0;
    for (double x : v) mean += x;
    mean /= v.size();
    for (double x : v) square += (x - mean) * (x - mean);
    return std::pair<double, double>(mean, square / (v.size() - 1));
  };
  const auto [mean_25, variance_25] = mean_and_variance(at_25);
  const auto [mean_100, variance_100] = mean_and_variance(at_100);
  EXPECT_NEAR(mean_25, 0.0125, 3 * 0.009 * 5.0 / 20.0);  // 3 standard errors
  EXPECT_NEAR(mean_100, 0.05, 3 * 0.009 * 10.0 / 20.0);
  EXPECT_NEAR(variance_25 / (0.009 * 0.009 * 25.0), 1.0, 0.25);
  EXPECT_NEAR(variance_100 / (0.009 * 0.009 * 100.0), 1.0, 0.25);
}

TEST(Sim2RealTest, ThePaperPresetAddsSim2RealFlightsAndKeepsTheOthers) {
  const std::vector<PresetFile> files = PaperPreset(2024);
  ASSERT_EQ(files.size(), 8u);
  for (int i = 0; i < 3; ++i) {
    const FlightSpec& field = files[2 + i].segments[0];
    const FlightSpec& real = files[5 + i].segments[0];
    EXPECT_EQ(files[2 + i].file_name, "field_subject" + std::to_string(i + 1) + ".lcmlog");
    EXPECT_EQ(files[5 + i].file_name, "sim2real_subject" + std::to_string(i + 1) + ".lcmlog");
    EXPECT_EQ(real.domain, Domain::kSim2Real);
    EXPECT_EQ(real.subject, i + 1);
    EXPECT_EQ(real.room_seed, files[5].segments[0].room_seed);  // one room, as the field files
    EXPECT_NE(real.seed, field.seed);
    EXPECT_NE(real.room_seed, field.room_seed);
    // The field files keep the seeds they had before sim2real existed.
    EXPECT_EQ(field.seed, DeriveSeed(2024, "field", i + 1));
    EXPECT_EQ(*field.room_seed, DeriveSeed(2024, "field_room"));
  }
}

}  // namespace
}  // namespace nanotune::sim
