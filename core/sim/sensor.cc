#include "core/sim/sensor.h"

#include <algorithm>
#include <array>
#include <cmath>

#include <opencv2/imgproc.hpp>

#include "core/sim/random.h"

namespace nanotune::sim {

SensorModel SensorModelFor(Domain domain) {
  SensorModel model;
  // Both cameras expose for the scene with the same target level: a game engine's
  // camera auto-exposes too. A fixed exposure here made sim frames brighter (mean
  // gray ~160) than any field frame (~105), and the pretrained network read the
  // brightness as distance and height (docs/simulator.md, "Domain shift").
  model.auto_exposure = true;
  model.ae_target = 0.25f;
  model.ae_adaptation = 0.7f;
  if (domain == Domain::kSim) return model;
  if (domain == Domain::kSim2Real) return Sim2RealSensorModel(Sim2RealParams::Defaults());
  model.ae_jitter = 0.05f;
  model.lens_blur_sigma_px = 0.7f;
  model.motion_blur = true;
  model.vignetting = 0.5f;
  model.shot_noise = 0.15f;
  model.read_noise_dn = 1.5f;
  model.row_noise_dn = 0.8f;
  model.fixed_pattern_dn = 1.2f;
  model.gamma = 1.8f;
  model.black_level = 0.05f;
  return model;
}

SensorModel Sim2RealSensorModel(const Sim2RealParams& params) {
  SensorModel model = SensorModelFor(Domain::kField);
  model.vignetting = static_cast<float>(1.0 - params.corner_illumination);
  model.ae_target = static_cast<float>(params.ae_target);
  model.ae_jitter = static_cast<float>(params.ae_jitter);
  model.gamma = static_cast<float>(params.tone_gamma);
  model.black_level = static_cast<float>(params.black_level);
  model.exposure_time_per_unit_s = static_cast<float>(params.exposure_time_per_unit_s);
  model.exposure_time_max_s = static_cast<float>(params.exposure_time_max_s);
  model.lens_blur_sigma_px = static_cast<float>(params.lens_blur_sigma_px);
  model.read_noise_dn = static_cast<float>(params.read_noise_dn);
  model.row_noise_dn = static_cast<float>(params.row_noise_dn);
  model.flicker_depth = static_cast<float>(params.flicker_depth);
  model.flicker_hz = static_cast<float>(params.flicker_hz);
  model.banding_period_rows = static_cast<float>(params.banding_period_rows);
  return model;
}

float FlickerBandAmplitude(const SensorModel& model, float exposure_time_s) {
  const double x = M_PI * model.flicker_hz * exposure_time_s;
  const double sinc = std::abs(x) < 1e-9 ? 1.0 : std::sin(x) / x;
  return static_cast<float>(model.flicker_depth * std::abs(sinc));
}

float MeterRadiance(const cv::Mat& radiance) {
  double sum = 0.0;
  int count = 0;
  for (int r = 2; r < radiance.rows; r += 4) {
    const float* row = radiance.ptr<float>(r);
    for (int c = 2; c < radiance.cols; c += 4) {
      sum += row[c];
      ++count;
    }
  }
  return count > 0 ? static_cast<float>(sum / count) : 0.0f;
}

float NextExposure(float exposure, float metered_radiance, const SensorModel& model) {
  if (!model.auto_exposure) return model.fixed_exposure;
  const float level = std::max(exposure * metered_radiance, 1e-4f);
  const float log_error = std::log(model.ae_target / level);
  return std::clamp(exposure * std::exp(model.ae_adaptation * log_error), model.exposure_min, model.exposure_max);
}

Sensor::Sensor(const SensorModel& model, cv::Size size, uint64_t camera_seed) : model_(model) {
  tone_curve_.resize(kToneSteps + 1);
  for (int i = 0; i <= kToneSteps; ++i) {
    const double linear = static_cast<double>(i) / kToneSteps;
    const double out = model.black_level + (1.0 - model.black_level) * std::pow(linear, 1.0 / model.gamma);
    tone_curve_[i] = static_cast<uint8_t>(std::clamp(std::lround(255.0 * out), 0L, 255L));
  }
  if (model.fixed_pattern_dn > 0.0f) {
    fixed_pattern_.create(size, CV_32F);
    Rng rng(camera_seed);
    for (int r = 0; r < size.height; ++r) {
      for (int c = 0; c < size.width; ++c) {
        fixed_pattern_.at<float>(r, c) = model.fixed_pattern_dn * static_cast<float>(rng.Normal());
      }
    }
  }
}

namespace {

// A normalised 1-D box kernel `length` pixels long (fractional ends), odd size.
cv::Mat BoxKernel(float length) {
  length = std::max(length, 1.0f);
  const int half = static_cast<int>(std::ceil(0.5f * (length - 1.0f)));
  cv::Mat kernel(2 * half + 1, 1, CV_32F, cv::Scalar(1.0f));
  const float end = 0.5f * (length - (2 * half - 1));  // weight of each end tap
  if (half > 0) {
    kernel.at<float>(0) = end;
    kernel.at<float>(2 * half) = end;
  }
  return kernel / cv::sum(kernel)[0];
}

}  // namespace

void Sensor::Expose(const cv::Mat& radiance, float exposure, const ImageMotion& motion, uint64_t noise_seed,
                    cv::Mat* image) const {
  const SensorModel& model = model_;
  cv::Mat linear = radiance * exposure;
  if (model.lens_blur_sigma_px > 0.0f) {
    // 5x5 holds a sigma up to 1 px (the field camera's 0.7); wider blurs get OpenCV's size.
    const cv::Size kernel = model.lens_blur_sigma_px <= 1.0f ? cv::Size(5, 5) : cv::Size(0, 0);
    cv::GaussianBlur(linear, linear, kernel, model.lens_blur_sigma_px, model.lens_blur_sigma_px, cv::BORDER_REFLECT);
  }
  const float exposure_time =
      std::min(exposure * model.exposure_time_per_unit_s, model.exposure_time_max_s);
  const float analog_gain = std::max(1.0f, exposure * model.exposure_time_per_unit_s / model.exposure_time_max_s);
  if (model.motion_blur) {
    // Blur along u and v by the distances travelled during the exposure (a box
    // rather than a line for oblique motion: the motion is mostly horizontal).
    const float length_u = std::min(15.0f, exposure_time * std::abs(motion.du));
    const float length_v = std::min(15.0f, exposure_time * std::abs(motion.dv));
    if (length_u > 1.0f || length_v > 1.0f) {
      cv::sepFilter2D(linear, linear, -1, BoxKernel(length_u), BoxKernel(length_v), cv::Point(-1, -1), 0.0,
                      cv::BORDER_REFLECT);
    }
  }

  Rng rng(noise_seed);
  // Drawn only when there are bands, so that the other cameras' noise keeps its bits.
  const float band_amplitude = model.flicker_depth > 0.0f ? FlickerBandAmplitude(model, exposure_time) : 0.0f;
  const float band_phase = model.flicker_depth > 0.0f ? static_cast<float>(2.0 * M_PI * rng.Uniform()) : 0.0f;
  const float band_step = model.flicker_depth > 0.0f ? static_cast<float>(2.0 * M_PI) / model.banding_period_rows : 0.0f;
  const bool noisy = model.shot_noise > 0 || model.read_noise_dn > 0 || model.row_noise_dn > 0;
  const float cx = 0.5f * linear.cols, cy = 0.5f * linear.rows;
  const float inv_corner2 = 1.0f / (cx * cx + cy * cy);
  const float read_sigma = model.read_noise_dn * analog_gain;
  image->create(linear.rows, linear.cols, CV_8U);
  for (int r = 0; r < linear.rows; ++r) {
    const float* in = linear.ptr<float>(r);
    uint8_t* out = image->ptr<uint8_t>(r);
    const float row_offset = model.row_noise_dn > 0 ? model.row_noise_dn * rng.FastNormal() : 0.0f;
    const float dy = r + 0.5f - cy;
    const float band_gain = band_amplitude > 0.0f ? 1.0f + band_amplitude * std::sin(band_step * r + band_phase) : 1.0f;
    for (int c = 0; c < linear.cols; ++c) {
      float dn = 255.0f * in[c];
      if (model.vignetting > 0) {
        const float dx = c + 0.5f - cx;
        dn *= 1.0f - model.vignetting * (dx * dx + dy * dy) * inv_corner2;
      }
      if (band_amplitude > 0.0f) dn *= band_gain;
      if (noisy) {
        // Shot and read noise are independent: one draw with the summed variance.
        const float variance = std::max(dn, 0.0f) * model.shot_noise * analog_gain + read_sigma * read_sigma;
        dn += std::sqrt(variance) * rng.FastNormal() + row_offset;
      }
      if (!fixed_pattern_.empty()) dn += fixed_pattern_.at<float>(r, c);
      const int index = std::clamp(static_cast<int>(dn * (kToneSteps / 255.0f) + 0.5f), 0, kToneSteps);
      out[c] = tone_curve_[index];
    }
  }
}

}  // namespace nanotune::sim
