#pragma once
// Seeded data augmentation for fine-tuning (the paper's "Data augmentation"):
// photometric changes cheap enough for an MCU (exposure gain, contrast, Gaussian
// noise, box blur, vignetting), a horizontal flip that mirrors the labels and the
// odometry, and time reversal of state-consistency pairs.
//
// Geometry of the flip: mirroring the image about its vertical centre line is the
// reflection M = diag(1, -1, 1) of the drone frame (x forward, y left, z up). A 4-DOF
// transform T = Trans(x, y, z) Rz(phi) becomes M T M = Trans(x, -y, z) Rz(-phi), for
// labels, drone odometry and subject motion alike; since M (A B) M = (M A M)(M B M), a
// pair whose poses agree before the flip agrees after it.

#include <cstdint>
#include <optional>
#include <random>

#include <opencv2/core.hpp>

#include "core/geometry/pose4.h"

namespace nanotune::data {

// The random source of the data pipeline: std::mt19937_64 (whose output the C++
// standard fixes) with distributions implemented here, so that a seed gives the same
// bits with any standard library.
class SeededRandom {
 public:
  explicit SeededRandom(uint64_t seed) : engine_(seed) {}

  uint64_t Next() { return engine_(); }
  double Uniform() { return static_cast<double>(engine_() >> 11) * 0x1.0p-53; }  // [0, 1)
  double Uniform(double low, double high) { return low + (high - low) * Uniform(); }
  bool Bernoulli(double probability) { return Uniform() < probability; }
  int UniformInt(int n);  // [0, n), unbiased (rejection); n >= 1
  double Normal();        // standard normal, Box-Muller

  // A seed for stream `stream` derived from `seed` (splitmix64), e.g. one per epoch
  // and frame, so that augmentations do not depend on processing order.
  static uint64_t DeriveSeed(uint64_t seed, uint64_t stream);

 private:
  std::mt19937_64 engine_;
  bool has_spare_normal_ = false;
  double spare_normal_ = 0.0;
};

// Photometric augmentation of an 8-bit gray frame. Each transform is drawn
// independently per call; the defaults follow the ranges used to train Frontnet
// (exposure gain 0.7..2.0, 3x3 blur, vignetting) with mild contrast and noise.
struct PhotometricOptions {
  // Exposure: pixel values multiplied by a gain uniform in [min, max].
  double exposure_gain_min = 0.7;
  double exposure_gain_max = 2.0;
  // Contrast: deviations from the frame's mean scaled by a factor uniform in [min, max].
  double contrast_min = 0.7;
  double contrast_max = 1.3;
  // Gaussian pixel noise, sigma (gray levels) uniform in [min, max] (drawn from a
  // 2^16-bin quantile table: truncated at about +-4.3 sigma, which pixels cannot tell).
  double noise_sigma_min = 0.0;
  double noise_sigma_max = 8.0;
  // Box blur (kernel blur_kernel x blur_kernel) applied with this probability.
  double blur_probability = 0.5;
  int blur_kernel = 3;
  // Vignetting: brightness scaled by 1 - s * (r / r_corner)^2, s uniform in
  // [0, vignetting_strength_max], applied with this probability.
  double vignetting_probability = 0.5;
  double vignetting_strength_max = 0.5;
};

// Returns a new CV_8UC1 frame of the same size. Throws std::invalid_argument for an
// empty or non-CV_8UC1 frame or inconsistent options.
cv::Mat AugmentPhotometric(const cv::Mat& frame, const PhotometricOptions& options,
                           SeededRandom& random);

// ---- Flip and time reversal -------------------------------------------------------------

cv::Mat FlipHorizontally(const cv::Mat& frame);
// (x, y, z, phi) -> (x, -y, z, -phi): labels, odometry D_i->D_j and subject motion.
geometry::Pose4d MirrorPose(const geometry::Pose4d& pose);

// One fine-tuning frame; the label is absent when the setup has no target for it.
struct TrainingFrame {
  cv::Mat image;
  std::optional<geometry::Pose4d> label;
};

// A state-consistency pair with the conventions of core/geometry/state_consistency.h.
struct TrainingPair {
  TrainingFrame first;   // frame i
  TrainingFrame second;  // frame j
  geometry::Pose4d odometry_ij;                                    // D_j in D_i
  geometry::Pose4d subject_motion_ij = geometry::Pose4d::Identity();  // H_j in H_i
};

TrainingFrame Flip(const TrainingFrame& frame);
TrainingPair Flip(const TrainingPair& pair);
// Swaps the frames and inverts odometry and subject motion: the same pair seen backwards
// in time, so that motions are symmetric about the identity over the fine-tune set.
TrainingPair Reverse(const TrainingPair& pair);

// What the trainer applies per sample.
struct AugmentationOptions {
  bool photometric = true;
  PhotometricOptions photometric_options;
  double flip_probability = 0.5;
  double reverse_probability = 0.5;  // pairs only
};

TrainingFrame Augment(const TrainingFrame& frame, const AugmentationOptions& options,
                      SeededRandom& random);
// One flip / reversal decision for the whole pair; photometric draws per frame.
TrainingPair Augment(const TrainingPair& pair, const AugmentationOptions& options,
                     SeededRandom& random);

}  // namespace nanotune::data
