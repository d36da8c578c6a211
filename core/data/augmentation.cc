#include "core/data/augmentation.h"

#include <cmath>
#include <limits>
#include <numbers>
#include <stdexcept>
#include <string>
#include <vector>

#include <opencv2/imgproc.hpp>

#include "core/util/mix64.h"

namespace nanotune::data {

int SeededRandom::UniformInt(int n) {
  if (n < 1) throw std::invalid_argument("UniformInt: n must be >= 1, got " + std::to_string(n));
  const uint64_t range = static_cast<uint64_t>(n);
  // Largest multiple of range that fits: values at or above it are rejected.
  const uint64_t limit = std::numeric_limits<uint64_t>::max() -
                         std::numeric_limits<uint64_t>::max() % range;
  uint64_t value;
  do {
    value = engine_();
  } while (value >= limit);
  return static_cast<int>(value % range);
}

double SeededRandom::Normal() {
  if (has_spare_normal_) {
    has_spare_normal_ = false;
    return spare_normal_;
  }
  // 1 - Uniform() is in (0, 1], so the log is finite.
  const double radius = std::sqrt(-2.0 * std::log(1.0 - Uniform()));
  const double angle = 2.0 * std::numbers::pi * Uniform();
  spare_normal_ = radius * std::sin(angle);
  has_spare_normal_ = true;
  return radius * std::cos(angle);
}

uint64_t SeededRandom::DeriveSeed(uint64_t seed, uint64_t stream) {
  return Mix64(seed + 0x9e3779b97f4a7c15ULL * stream);  // splitmix64's (stream + 1)-th output
}

namespace {

void CheckRange(double low, double high, const char* name) {
  if (!(low <= high)) {
    throw std::invalid_argument(std::string("PhotometricOptions: ") + name + " range [" +
                                std::to_string(low) + ", " + std::to_string(high) +
                                "] is empty");
  }
}

void CheckFrame(const cv::Mat& frame) {
  if (frame.empty() || frame.type() != CV_8UC1) {
    throw std::invalid_argument("augmentation expects a non-empty CV_8UC1 frame, got type " +
                                std::to_string(frame.type()) + " of " +
                                std::to_string(frame.cols) + "x" + std::to_string(frame.rows));
  }
}

// Standard-normal quantiles at the centres of 2^16 equal-probability bins: a 16-bit
// random index then yields a normal variate (truncated at about +-4.3 sigma) without
// transcendental functions, so one 64-bit draw serves four pixels. Exact Box-Muller
// per pixel cost ~0.37 ms per 160x96 frame, ten times the rest of the augmentation.
const std::vector<float>& NormalQuantileTable() {
  static const std::vector<float> table = [] {
    constexpr int kBins = 1 << 16;
    std::vector<float> t(kBins);
    for (int k = 0; k < kBins; ++k) {
      const double p = (k + 0.5) / kBins;
      // Phi(x) = erfc(-x / sqrt 2) / 2 is increasing: bisect for Phi(x) = p.
      double low = -10.0, high = 10.0;
      for (int it = 0; it < 60; ++it) {
        const double mid = 0.5 * (low + high);
        (0.5 * std::erfc(-mid / std::numbers::sqrt2) < p ? low : high) = mid;
      }
      t[k] = static_cast<float>(0.5 * (low + high));
    }
    return t;
  }();
  return table;
}

void AddGaussianNoise(cv::Mat& image, double sigma, SeededRandom& random) {
  const std::vector<float>& quantile = NormalQuantileTable();
  const float s = static_cast<float>(sigma);
  uint64_t bits = 0;
  int left = 0;
  for (int r = 0; r < image.rows; ++r) {
    float* row = image.ptr<float>(r);
    for (int c = 0; c < image.cols; ++c) {
      if (left == 0) {
        bits = random.Next();
        left = 4;
      }
      row[c] += s * quantile[bits & 0xffff];
      bits >>= 16;
      --left;
    }
  }
}

}  // namespace

cv::Mat AugmentPhotometric(const cv::Mat& frame, const PhotometricOptions& options,
                           SeededRandom& random) {
  CheckFrame(frame);
  CheckRange(options.exposure_gain_min, options.exposure_gain_max, "exposure gain");
  CheckRange(options.contrast_min, options.contrast_max, "contrast");
  CheckRange(options.noise_sigma_min, options.noise_sigma_max, "noise sigma");
  if (options.blur_kernel < 1) {
    throw std::invalid_argument("PhotometricOptions: blur_kernel must be >= 1, got " +
                                std::to_string(options.blur_kernel));
  }
  // Every draw happens unconditionally and in a fixed order, so that changing one
  // option does not shift the random stream of the others.
  const double gain = random.Uniform(options.exposure_gain_min, options.exposure_gain_max);
  const double contrast = random.Uniform(options.contrast_min, options.contrast_max);
  const bool vignette = random.Bernoulli(options.vignetting_probability);
  const double vignette_strength = random.Uniform(0.0, options.vignetting_strength_max);
  const bool blur = random.Bernoulli(options.blur_probability);
  const double noise_sigma = random.Uniform(options.noise_sigma_min, options.noise_sigma_max);

  cv::Mat image;
  frame.convertTo(image, CV_32F, gain);
  const double mean = cv::mean(image)[0];
  image = (image - mean) * contrast + mean;
  if (vignette) {
    const double cx = 0.5 * (image.cols - 1), cy = 0.5 * (image.rows - 1);
    const double corner_sq = cx * cx + cy * cy;
    for (int r = 0; r < image.rows; ++r) {
      float* row = image.ptr<float>(r);
      for (int c = 0; c < image.cols; ++c) {
        const double d_sq = (c - cx) * (c - cx) + (r - cy) * (r - cy);
        row[c] *= static_cast<float>(1.0 - vignette_strength * d_sq / corner_sq);
      }
    }
  }
  if (blur) {
    cv::blur(image, image, cv::Size(options.blur_kernel, options.blur_kernel), cv::Point(-1, -1),
             cv::BORDER_REFLECT_101);
  }
  if (noise_sigma > 0.0) AddGaussianNoise(image, noise_sigma, random);
  cv::Mat out;
  image.convertTo(out, CV_8U);  // rounds and saturates to 0..255
  return out;
}

cv::Mat FlipHorizontally(const cv::Mat& frame) {
  cv::Mat out;
  cv::flip(frame, out, 1);
  return out;
}

geometry::Pose4d MirrorPose(const geometry::Pose4d& pose) {
  return geometry::Pose4d{pose.x, -pose.y, pose.z, -pose.phi};
}

TrainingFrame Flip(const TrainingFrame& frame) {
  TrainingFrame out{FlipHorizontally(frame.image), std::nullopt};
  if (frame.label) out.label = MirrorPose(*frame.label);
  return out;
}

TrainingPair Flip(const TrainingPair& pair) {
  return TrainingPair{Flip(pair.first), Flip(pair.second), MirrorPose(pair.odometry_ij),
                      MirrorPose(pair.subject_motion_ij)};
}

TrainingPair Reverse(const TrainingPair& pair) {
  return TrainingPair{pair.second, pair.first, pair.odometry_ij.Inverse(),
                      pair.subject_motion_ij.Inverse()};
}

namespace {

TrainingFrame Photometric(const TrainingFrame& frame, const AugmentationOptions& options,
                          SeededRandom& random) {
  if (!options.photometric) return frame;
  return TrainingFrame{AugmentPhotometric(frame.image, options.photometric_options, random),
                       frame.label};
}

}  // namespace

TrainingFrame Augment(const TrainingFrame& frame, const AugmentationOptions& options,
                      SeededRandom& random) {
  const bool flip = random.Bernoulli(options.flip_probability);
  const TrainingFrame out = Photometric(frame, options, random);
  return flip ? Flip(out) : out;
}

TrainingPair Augment(const TrainingPair& pair, const AugmentationOptions& options,
                     SeededRandom& random) {
  const bool flip = random.Bernoulli(options.flip_probability);
  const bool reverse = random.Bernoulli(options.reverse_probability);
  TrainingPair out{Photometric(pair.first, options, random),
                   Photometric(pair.second, options, random), pair.odometry_ij,
                   pair.subject_motion_ij};
  if (flip) out = Flip(out);
  if (reverse) out = Reverse(out);
  return out;
}

}  // namespace nanotune::data
