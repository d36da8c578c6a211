#pragma once
// The float path's data augmentation (core/data/augmentation.h) in integer arithmetic,
// for the integer (GAP8) fine-tune: photometric changes of an 8-bit frame, the
// horizontal flip with mirrored poses and the time reversal of a pair.
//
// Random draws. A std::mt19937_64 (integer, fixed by the C++ standard) per item, seeded
// as the float path seeds it, draws the same 64-bit words in the same order as
// data::SeededRandom does for data::Augment: every decision (flip, reversal, blur,
// vignetting) is the float path's for the same seed, and every uniform value is the
// float one's to 2^-16. With u = word >> 11 (53 bits) the float path's Uniform() is
// u 2^-53; here
//   Bernoulli(p):        u < ceil(p 2^53)              (the same decision, exactly)
//   Uniform(lo, hi) Q16: lo + floor((hi - lo) (word >> 32) 2^-32)   (lo, hi in Q16)
// The noise does not come from that stream: the float path takes one word per four
// pixels from it; here the same number of words is skipped (so the next frame's draws
// are still the float path's) and the noise words come from a counter hash of the
// frame's own seed (Mix64, see AugmentPhotometricQ).
//
// Photometric steps, on Q16 gray levels v (int32, a pixel p is p 2^16), in the float
// path's order, each rounded to nearest with ties toward +infinity (RoundShift) unless
// said otherwise:
//   gain:      v = p g                                 (exact; g in Q16)
//   mean:      mu = DivRound(sum v, pixels)            (ties away from zero)
//   contrast:  v = mu + RoundShift((v - mu) c, 16)     (c in Q16)
//   vignette:  v = RoundShift(v f, 16), f = 2^16 - DivRound(s_q16 d2, d2_corner)
//              with d2 = (2 col - (cols - 1))^2 + (2 row - (rows - 1))^2 (four times
//              the squared distance from the centre, an integer) and d2_corner its
//              corner value (ties away from zero)
//   blur:      v = DivRound(sum of the k x k window, k^2), borders reflect-101 as
//              cv::BORDER_REFLECT_101 (ties away from zero)
//   noise:     v += RoundShift(sigma_q16 z_q16, 16), z_q16 = RoundShift(sqrt(3) 2^30
//              (u1 + u2 + u3 + u4 - 131070), 30) from four 16-bit fields of one word
//              per pixel: the Irwin-Hall sum of 4 uniforms, zero mean, unit variance
//              (to 2^-32), truncated at +-sqrt(12) = +-3.46 sigma (the float path's
//              quantile table: +-4.3 sigma; at sigma <= 8 gray levels neither tail
//              reaches a pixel more than 28 levels away, and the output saturates)
//   output:    Sat(RoundShift(v, 16), 0, 255)          (float: cvRound, ties to even)
// Each step's rounding is at most half a Q16 unit, so before the noise a pixel differs
// from the float path's (float32) value by far less than a gray level; the output
// differs by at most one level where the two round on either side of a half.

#include <cstdint>
#include <random>
#include <span>

#include "quant/int/losses.h"

namespace nanotune::quant {

// data::PhotometricOptions in integer form (quant/int_finetune.cc converts them from
// their IEEE bits, quant/int/ieee.h). Ranges are Q16; probabilities the 53-bit
// thresholds of BernoulliThreshold53.
struct PhotometricOptionsQ {
  int32_t exposure_gain_min_q16 = 45875, exposure_gain_max_q16 = 131072;  // 0.7, 2.0
  int32_t contrast_min_q16 = 45875, contrast_max_q16 = 85197;             // 0.7, 1.3
  int32_t noise_sigma_min_q16 = 0, noise_sigma_max_q16 = 524288;          // 0, 8 gray levels
  uint64_t blur_threshold53 = uint64_t{1} << 52;                          // 0.5
  int blur_kernel = 3;                                                    // odd, >= 1
  uint64_t vignetting_threshold53 = uint64_t{1} << 52;                    // 0.5
  int32_t vignetting_strength_max_q16 = 32768;                            // 0.5
};

// data::AugmentationOptions in integer form.
struct AugmentationOptionsQ {
  bool photometric = true;
  PhotometricOptionsQ photometric_options;
  uint64_t flip_threshold53 = uint64_t{1} << 52;
  uint64_t reverse_threshold53 = uint64_t{1} << 52;
};

// Throws std::invalid_argument naming the option for an empty range, a negative noise
// sigma, gain or contrast, a strength outside [0, 1] or an even or non-positive
// kernel.
void CheckAugmentationOptions(const AugmentationOptionsQ& options);

// What one frame's photometric draws came out as (for tests and the documentation's
// claims; the frame itself is what the trainer uses).
struct PhotometricDraws {
  int32_t gain_q16 = 0, contrast_q16 = 0, noise_sigma_q16 = 0, vignette_strength_q16 = 0;
  bool vignette = false, blur = false;
};

// The random source of one item: std::mt19937_64 words, seeded as
// data::SeededRandom is, and the float path's draws from them (see the header comment).
class ItemRandom {
 public:
  explicit ItemRandom(uint64_t seed) : engine_(seed) {}

  uint64_t Next() { return engine_(); }
  bool Bernoulli(uint64_t threshold53) { return (Next() >> 11) < threshold53; }
  // The float path's Uniform(lo, hi) of `word` in Q16: lo + floor((hi - lo) (word >>
  // 32) 2^-32), in [lo, hi) for lo < hi (lo <= hi required).
  static int32_t UniformQ16(uint64_t word, int32_t lo_q16, int32_t hi_q16) {
    const uint64_t width = static_cast<uint64_t>(int64_t{hi_q16} - lo_q16);  // < 2^32: the product fits
    return static_cast<int32_t>(lo_q16 + static_cast<int64_t>(width * (word >> 32) >> 32));
  }
  // Draws and drops `count` words (the float path's noise words).
  void Skip(uint64_t count) { engine_.discard(count); }

 private:
  std::mt19937_64 engine_;
};

// Photometric augmentation of a rows x cols 8-bit frame into `out` (same size; may not
// alias `in`). Draws from `random` as data::AugmentPhotometric does; the noise comes
// from Mix64 of `noise_seed` and the word's index. Returns the draws.
PhotometricDraws AugmentPhotometricQ(std::span<const uint8_t> in, int rows, int cols,
                                     const PhotometricOptionsQ& options, ItemRandom& random, uint64_t noise_seed,
                                     std::span<uint8_t> out);

// Mirrors each row of a rows x cols frame in place (cv::flip about the vertical axis).
void FlipFrameHorizontally(std::span<uint8_t> frame, int rows, int cols);

// (x, y, z, phi) -> (x, -y, z, -phi), exact (phi = pi stays pi: -pi wraps to pi).
PoseQ16 MirrorPoseQ16(const PoseQ16& pose);

// The inverse of Trans(x, y, z) Rz(phi) in Q16: (-(c x + s y), s x - c y, -z, -phi)
// with Q30 sine and cosine (trig.h); x and y rounded to nearest (RoundShift by 30), phi
// wrapped into (-pi, pi]. Inverting twice gives the pose back within 2 Q16 units in x
// and y for |x|, |y| below 2^13 m, exactly in z and phi.
PoseQ16 InversePoseQ16(const PoseQ16& pose);

}  // namespace nanotune::quant
