#include "quant/int/augment.h"

#include <algorithm>
#include <stdexcept>
#include <string>
#include <vector>

#include "core/util/mix64.h"
#include "quant/int/fixed_point.h"
#include "quant/int/trig.h"

namespace nanotune::quant {
namespace {

constexpr int64_t kOneQ16 = int64_t{1} << 16;
constexpr int64_t kSqrt3Q30 = 1859775393;  // round(sqrt(3) 2^30): unit variance of the 4-uniform sum
constexpr int64_t kIrwinHallMean = 2 * 65535;  // of the sum of four 16-bit fields

void CheckRange(int32_t lo, int32_t hi, int32_t limit, const char* name) {
  if (lo < 0 || lo > hi || hi > limit) {
    throw std::invalid_argument(std::string("augmentation: the ") + name + " range [" + std::to_string(lo) + ", " +
                                std::to_string(hi) + "] (Q16) must satisfy 0 <= min <= max <= " +
                                std::to_string(limit) + " on the integer path");
  }
}

// cv::BORDER_REFLECT_101: ... 2 1 | 0 1 2 ... n-1 | n-2 n-3 ...
int Reflect101(int i, int n) {
  if (n == 1) return 0;
  while (i < 0 || i >= n) i = i < 0 ? -i : 2 * n - 2 - i;
  return i;
}

void ApplyGainAndContrast(std::span<const uint8_t> in, int32_t gain_q16, int32_t contrast_q16,
                          std::vector<int32_t>& v) {
  int64_t sum = 0;
  for (size_t k = 0; k < in.size(); ++k) {
    v[k] = int32_t{in[k]} * gain_q16;
    sum += v[k];
  }
  const int64_t mean = static_cast<int64_t>(DivRound(sum, static_cast<int64_t>(in.size())));
  for (int32_t& x : v) x = static_cast<int32_t>(mean + RoundShift<int64_t>((x - mean) * contrast_q16, 16));
}

void ApplyVignette(int rows, int cols, int32_t strength_q16, std::vector<int32_t>& v) {
  // Twice the coordinates from the centre, so that a half-pixel centre is an integer.
  const int64_t corner = int64_t{cols - 1} * (cols - 1) + int64_t{rows - 1} * (rows - 1);
  if (corner == 0) return;  // one pixel: at the centre, factor 1
  for (int r = 0; r < rows; ++r) {
    const int64_t dy = 2 * r - (rows - 1);
    for (int c = 0; c < cols; ++c) {
      const int64_t dx = 2 * c - (cols - 1);
      const int64_t factor = kOneQ16 - static_cast<int64_t>(DivRound(strength_q16 * (dx * dx + dy * dy), corner));
      int32_t& x = v[int64_t{r} * cols + c];
      x = static_cast<int32_t>(RoundShift<int64_t>(x * factor, 16));
    }
  }
}

// Box blur k x k, borders reflect-101: the exact window sums (row sums, then column
// sums of them), each divided by k^2 once.
void ApplyBoxBlur(int rows, int cols, int kernel, std::vector<int32_t>& v) {
  const int radius = kernel / 2;
  std::vector<int64_t> row_sums(v.size());
  for (int r = 0; r < rows; ++r) {
    const int32_t* row = v.data() + int64_t{r} * cols;
    for (int c = 0; c < cols; ++c) {
      int64_t s = 0;
      for (int d = -radius; d <= radius; ++d) s += row[Reflect101(c + d, cols)];
      row_sums[int64_t{r} * cols + c] = s;
    }
  }
  const int64_t taps = int64_t{kernel} * kernel;
  for (int r = 0; r < rows; ++r) {
    for (int c = 0; c < cols; ++c) {
      int64_t s = 0;
      for (int d = -radius; d <= radius; ++d) s += row_sums[int64_t{Reflect101(r + d, rows)} * cols + c];
      v[int64_t{r} * cols + c] = static_cast<int32_t>(DivRound(s, taps));
    }
  }
}

void AddNoise(int32_t sigma_q16, uint64_t noise_seed, std::vector<int32_t>& v) {
  for (size_t k = 0; k < v.size(); ++k) {
    const uint64_t word = MixSeed(noise_seed, k);
    const int64_t sum = int64_t(word & 0xffff) + int64_t((word >> 16) & 0xffff) + int64_t((word >> 32) & 0xffff) +
                        int64_t(word >> 48);
    const int64_t z_q16 = RoundShift<int64_t>((sum - kIrwinHallMean) * kSqrt3Q30, 30);
    v[k] = static_cast<int32_t>(v[k] + RoundShift<int64_t>(sigma_q16 * z_q16, 16));
  }
}

}  // namespace

void CheckAugmentationOptions(const AugmentationOptionsQ& options) {
  const PhotometricOptionsQ& p = options.photometric_options;
  // The limits keep every intermediate Q16 gray level inside int32 (8 x 255 x 8 + noise).
  CheckRange(p.exposure_gain_min_q16, p.exposure_gain_max_q16, 8 << 16, "exposure gain");
  CheckRange(p.contrast_min_q16, p.contrast_max_q16, 8 << 16, "contrast");
  CheckRange(p.noise_sigma_min_q16, p.noise_sigma_max_q16, 64 << 16, "noise sigma");
  CheckRange(0, p.vignetting_strength_max_q16, 1 << 16, "vignetting strength");
  if (p.blur_kernel < 1 || p.blur_kernel % 2 == 0) {
    throw std::invalid_argument("augmentation: blur_kernel must be odd and >= 1 on the integer path, got " +
                                std::to_string(p.blur_kernel));
  }
}

PhotometricDraws AugmentPhotometricQ(std::span<const uint8_t> in, int rows, int cols,
                                     const PhotometricOptionsQ& options, ItemRandom& random, uint64_t noise_seed,
                                     std::span<uint8_t> out) {
  const int64_t pixels = int64_t{rows} * cols;
  if (rows < 1 || cols < 1 || static_cast<int64_t>(in.size()) != pixels || out.size() != in.size()) {
    throw std::invalid_argument("AugmentPhotometricQ: a " + std::to_string(rows) + "x" + std::to_string(cols) +
                                " frame needs " + std::to_string(rows * cols) + " bytes in and out, got " +
                                std::to_string(in.size()) + " and " + std::to_string(out.size()));
  }
  // The float path's draws, in its order (data::AugmentPhotometric).
  PhotometricDraws d;
  d.gain_q16 = ItemRandom::UniformQ16(random.Next(), options.exposure_gain_min_q16, options.exposure_gain_max_q16);
  d.contrast_q16 = ItemRandom::UniformQ16(random.Next(), options.contrast_min_q16, options.contrast_max_q16);
  d.vignette = random.Bernoulli(options.vignetting_threshold53);
  d.vignette_strength_q16 = ItemRandom::UniformQ16(random.Next(), 0, options.vignetting_strength_max_q16);
  d.blur = random.Bernoulli(options.blur_threshold53);
  const uint64_t sigma_word = random.Next();
  d.noise_sigma_q16 = ItemRandom::UniformQ16(sigma_word, options.noise_sigma_min_q16, options.noise_sigma_max_q16);
  // The float path draws its noise words when its sigma (lo + (hi - lo) u) is positive.
  const bool float_draws_noise =
      options.noise_sigma_min_q16 > 0 ||
      (options.noise_sigma_max_q16 > options.noise_sigma_min_q16 && (sigma_word >> 11) != 0);

  std::vector<int32_t> v(pixels);
  ApplyGainAndContrast(in, d.gain_q16, d.contrast_q16, v);
  if (d.vignette) ApplyVignette(rows, cols, d.vignette_strength_q16, v);
  if (d.blur) ApplyBoxBlur(rows, cols, options.blur_kernel, v);
  if (d.noise_sigma_q16 > 0) AddNoise(d.noise_sigma_q16, noise_seed, v);
  if (float_draws_noise) random.Skip(static_cast<uint64_t>((pixels + 3) / 4));
  for (int64_t k = 0; k < pixels; ++k) out[k] = static_cast<uint8_t>(Saturate<int32_t>(RoundShift(v[k], 16), 0, 255));
  return d;
}

void FlipFrameHorizontally(std::span<uint8_t> frame, int rows, int cols) {
  for (int r = 0; r < rows; ++r) std::reverse(frame.begin() + int64_t{r} * cols, frame.begin() + int64_t{r + 1} * cols);
}

PoseQ16 MirrorPoseQ16(const PoseQ16& pose) {
  const int32_t minus_y = static_cast<int32_t>(std::min<int64_t>(-int64_t{pose[1]}, INT32_MAX));
  return {pose[0], minus_y, pose[2], WrapAngleQ16(-int64_t{pose[3]})};
}

PoseQ16 InversePoseQ16(const PoseQ16& pose) {
  const SinCos t = SinCosQ16(pose[3]);
  const int64_t x = pose[0], y = pose[1];
  const int64_t inv_x = -RoundShift<int64_t>(t.cos * x + t.sin * y, 30);
  const int64_t inv_y = RoundShift<int64_t>(t.sin * x - t.cos * y, 30);
  const auto fit = [](int64_t v) { return static_cast<int32_t>(Saturate<int64_t>(v, INT32_MIN + 1, INT32_MAX)); };
  return {fit(inv_x), fit(inv_y), fit(-int64_t{pose[2]}), WrapAngleQ16(-int64_t{pose[3]})};
}

}  // namespace nanotune::quant
