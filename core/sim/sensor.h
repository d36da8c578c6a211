#pragma once
// From scene radiance to the 8-bit frame the drone records: exposure (fixed, or
// auto-exposure with lag), lens and motion blur, vignetting, sensor noise (shot,
// read, row and fixed-pattern), the tone curve and 8-bit quantisation. The `sim`
// domain's camera is ideal (fixed exposure, no blur, no noise); the `field`
// camera has the HM01B0's imperfections. Parameters: docs/simulator.md.

#include <cstdint>
#include <vector>

#include <opencv2/core.hpp>

#include "core/sim/domain.h"

namespace nanotune::sim {

struct SensorModel {
  bool auto_exposure = false;
  float fixed_exposure = 0.7f;     // linear level = radiance * exposure (without AE)
  float ae_target = 0.25f;         // mean linear level the auto-exposure aims at
  float ae_adaptation = 0.7f;      // fraction of the (log) exposure error corrected per frame
  float ae_jitter = 0.0f;          // log-normal frame-to-frame exposure jitter (lamp flicker)
  float exposure_min = 0.05f;
  float exposure_max = 30.0f;
  float exposure_time_per_unit_s = 0.01f;  // exposure time at exposure 1 and analogue gain 1
  float exposure_time_max_s = 0.03f;       // longer exposures are made up by analogue gain
  float lens_blur_sigma_px = 0.0f;
  bool motion_blur = false;
  float vignetting = 0.0f;         // relative darkening at the image corners
  float shot_noise = 0.0f;         // variance per DN of signal (x analogue gain)
  float read_noise_dn = 0.0f;      // x analogue gain
  float row_noise_dn = 0.0f;       // one offset per row and frame
  float fixed_pattern_dn = 0.0f;   // one offset per pixel, fixed for the camera
  // Rolling-shutter flicker banding: lamps flicker at flicker_hz with this modulation
  // depth; each row integrates it over the exposure time, so rows are scaled by
  // 1 + depth |sinc(flicker_hz T)| sin(2 pi row / banding_period_rows + phase), with a
  // random phase per frame (FlickerBandAmplitude). 0: none.
  float flicker_depth = 0.0f;
  float flicker_hz = 100.0f;
  float banding_period_rows = 50.0f;
  float gamma = 2.2f;              // output = black + (1 - black) * linear^(1 / gamma)
  float black_level = 0.0f;
};

SensorModel SensorModelFor(Domain domain);
// The `sim2real` camera with the given causes (the field camera's model, changed by
// the vignetting, exposure, motion blur, noise and banding parameters).
SensorModel Sim2RealSensorModel(const Sim2RealParams& params);

// The relative amplitude of the flicker bands at an exposure time (seconds):
// depth x |sin(pi f T) / (pi f T)|, the flicker's modulation left after a row
// integrates it for T (zero when T is a whole number of flicker periods).
float FlickerBandAmplitude(const SensorModel& model, float exposure_time_s);

// Apparent image motion during the exposure, pixels per second.
struct ImageMotion {
  float du = 0.0f;
  float dv = 0.0f;
};

// Mean radiance seen by the auto-exposure (every 4th pixel, every 4th row).
float MeterRadiance(const cv::Mat& radiance);

// The exposure for the next frame given the last exposure and what it metered.
float NextExposure(float exposure, float metered_radiance, const SensorModel& model);

// A camera built from a model: its tone curve and its fixed-pattern offsets
// (the same for every flight taken with the camera `camera_seed`).
class Sensor {
 public:
  Sensor(const SensorModel& model, cv::Size size, uint64_t camera_seed);

  const SensorModel& model() const { return model_; }

  // Exposes one frame (CV_8U); `noise_seed` drives this frame's noise.
  void Expose(const cv::Mat& radiance, float exposure, const ImageMotion& motion, uint64_t noise_seed,
              cv::Mat* image) const;

 private:
  static constexpr int kToneSteps = 4096;
  SensorModel model_;
  std::vector<uint8_t> tone_curve_;  // kToneSteps + 1 entries over linear [0, 1]
  cv::Mat fixed_pattern_;            // CV_32F offsets in DN, or empty
};

}  // namespace nanotune::sim
