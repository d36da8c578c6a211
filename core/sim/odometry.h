#pragma once
// Onboard odometry from ground truth: the Flow-deck's x, y and the yaw come from
// optical flow and the IMU by dead reckoning, so their error is a Gaussian random
// walk (variance growing linearly with time); z comes from the time-of-flight
// range sensor, so its error is zero-mean Gaussian noise that grows with the
// range. Defaults and their rationale: docs/simulator.md.

#include <cstdint>

#include "core/data/flight.h"

namespace nanotune::sim {

struct OdometryNoise {
  double xy_random_walk = 0.03;    // m / sqrt(s), per axis
  double yaw_random_walk = 0.009;  // rad / sqrt(s) (~0.5 deg / sqrt(s))
  // Time-of-flight range noise: sigma_z = base + at_4m * (z / 4 m)^8, a few mm up
  // to 2.5 m and tens of cm near the sensor's 4 m limit.
  double z_sigma_base = 0.005;  // m
  double z_sigma_at_4m = 0.1;   // m, added at 4 m
  // Systematic drift (the `sim2real` domain; 0 elsewhere): the optical flow's scale
  // error, a fraction of the x, y distance flown since the first sample, and a
  // gyro bias that the yaw integrates, rad/s.
  double flow_scale_error = 0.0;
  double yaw_bias_rad_s = 0.0;

  // No noise: odometry equal to the drone's true pose.
  static OdometryNoise Perfect() { return OdometryNoise{0.0, 0.0, 0.0, 0.0}; }
};

// The z noise's standard deviation at an altitude (m).
double ZNoiseSigma(const OdometryNoise& noise, double altitude);

// Sets every sample's odometry to its drone_truth plus noise (the odometry frame
// O coincides with W at the first sample). Throws std::invalid_argument when a
// sample has no drone_truth or a noise parameter is negative.
void ApplyOdometryNoise(data::Flight* flight, const OdometryNoise& noise, uint64_t seed);

}  // namespace nanotune::sim
