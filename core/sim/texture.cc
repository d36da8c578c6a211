#include "core/sim/texture.h"

#include <algorithm>
#include <cmath>

#include <opencv2/imgproc.hpp>

namespace nanotune::sim {

cv::Mat FractalNoise(cv::Size size, float cell, int octaves, Rng& rng) {
  cv::Mat sum(size, CV_32F, cv::Scalar(0));
  float amplitude = 1.0f;
  float total = 0.0f;
  for (int octave = 0; octave < octaves && cell >= 1.0f; ++octave) {
    const int lattice_cols = static_cast<int>(std::ceil(size.width / cell)) + 2;
    const int lattice_rows = static_cast<int>(std::ceil(size.height / cell)) + 2;
    cv::Mat lattice(lattice_rows, lattice_cols, CV_32F);
    for (int r = 0; r < lattice_rows; ++r) {
      for (int c = 0; c < lattice_cols; ++c) lattice.at<float>(r, c) = rng.Uniform(-1.0, 1.0);
    }
    cv::Mat big;
    cv::resize(lattice, big, cv::Size(), cell, cell, cv::INTER_LINEAR);
    sum += amplitude * big(cv::Rect(0, 0, size.width, size.height));
    total += amplitude;
    amplitude *= 0.5f;
    cell *= 0.5f;
  }
  if (total > 0) sum /= total;
  return sum;
}

void AddNoise(cv::Mat& texture, float cell, int octaves, float amplitude, Rng& rng) {
  texture += amplitude * FractalNoise(texture.size(), cell, octaves, rng);
}

void PaintPlanks(cv::Mat& texture, float albedo, int board, float jitter, bool grain, Rng& rng) {
  board = std::max(board, 2);
  cv::Mat grain_noise;
  if (grain) {
    // Grain: noise stretched along the boards (rows of the texture).
    cv::Mat small = FractalNoise(cv::Size(std::max(2, texture.cols / 16), texture.rows), 3.0f, 2, rng);
    cv::resize(small, grain_noise, texture.size(), 0, 0, cv::INTER_LINEAR);
  }
  for (int r0 = 0; r0 < texture.rows; r0 += board) {
    // Boards are staggered: each row of boards has its own joint positions.
    const int length = board * rng.UniformInt(6, 14);
    int offset = rng.UniformInt(0, length - 1);
    for (int c0 = -offset; c0 < texture.cols; c0 += length) {
      const float value = albedo * static_cast<float>(1.0 + jitter * rng.Uniform(-1.0, 1.0));
      const cv::Rect plank = cv::Rect(c0, r0, length, board) & cv::Rect(0, 0, texture.cols, texture.rows);
      texture(plank).setTo(value);
      if (grain) texture(plank) += 0.12f * albedo * grain_noise(plank);
      FillRect(texture, cv::Rect(plank.x, plank.y, plank.width, 1), 0.45f * value);
      FillRect(texture, cv::Rect(plank.x, plank.y, 1, plank.height), 0.45f * value);
    }
  }
}

void PaintTiles(cv::Mat& texture, float albedo, float grout, int tile, float jitter, Rng& rng) {
  tile = std::max(tile, 3);
  for (int r0 = 0; r0 < texture.rows; r0 += tile) {
    for (int c0 = 0; c0 < texture.cols; c0 += tile) {
      const float value = albedo * static_cast<float>(1.0 + jitter * rng.Uniform(-1.0, 1.0));
      FillRect(texture, cv::Rect(c0, r0, tile, tile), value);
      FillRect(texture, cv::Rect(c0, r0, tile, 1), grout);
      FillRect(texture, cv::Rect(c0, r0, 1, tile), grout);
    }
  }
}

void PaintChecker(cv::Mat& texture, float albedo_a, float albedo_b, int square) {
  square = std::max(square, 1);
  for (int r = 0; r < texture.rows; ++r) {
    float* row = texture.ptr<float>(r);
    for (int c = 0; c < texture.cols; ++c) row[c] = ((r / square + c / square) % 2) ? albedo_a : albedo_b;
  }
}

void PaintCurtain(cv::Mat& texture, float albedo, float fold_texels, Rng& rng) {
  const double phase = rng.Uniform(0.0, 2.0 * M_PI);
  for (int c = 0; c < texture.cols; ++c) {
    const double fold = std::sin(2.0 * M_PI * c / fold_texels + phase) +
                        0.4 * std::sin(2.0 * M_PI * c / (0.37 * fold_texels) + 2.0 * phase);
    texture.col(c).setTo(albedo * static_cast<float>(1.0 + 0.25 * fold));
  }
}

void PaintPoster(cv::Mat& texture, const cv::Rect& rect, Rng& rng) {
  const cv::Rect r = rect & cv::Rect(0, 0, texture.cols, texture.rows);
  if (r.area() == 0) return;
  cv::Mat area = texture(r);
  const float base = static_cast<float>(rng.Uniform(0.1, 0.95));
  area.setTo(base);
  switch (rng.UniformInt(0, 2)) {
    case 0:  // blocks
      for (int i = 0, n = rng.UniformInt(2, 6); i < n; ++i) {
        const int w = rng.UniformInt(r.width / 6 + 1, r.width / 2 + 1);
        const int h = rng.UniformInt(r.height / 6 + 1, r.height / 2 + 1);
        FillRect(area, cv::Rect(rng.UniformInt(0, r.width - 1), rng.UniformInt(0, r.height - 1), w, h),
                 static_cast<float>(rng.Uniform(0.05, 1.0)));
      }
      break;
    case 1: {  // stripes
      const int period = rng.UniformInt(3, 12);
      const float other = static_cast<float>(rng.Uniform(0.05, 1.0));
      for (int c = 0; c < r.width; ++c) {
        if ((c / period) % 2) area.col(c).setTo(other);
      }
      break;
    }
    default:  // a photograph: smooth noise
      area += 0.35f * FractalNoise(area.size(), 8.0f, 3, rng);
      break;
  }
  // A thin dark frame.
  FillRect(area, cv::Rect(0, 0, r.width, 1), 0.08f);
  FillRect(area, cv::Rect(0, r.height - 1, r.width, 1), 0.08f);
  FillRect(area, cv::Rect(0, 0, 1, r.height), 0.08f);
  FillRect(area, cv::Rect(r.width - 1, 0, 1, r.height), 0.08f);
}

void PaintBookshelf(cv::Mat& texture, int shelf, Rng& rng) {
  shelf = std::max(shelf, 4);
  const float wood = static_cast<float>(rng.Uniform(0.2, 0.6));
  texture.setTo(0.5f * wood);
  for (int r0 = 0; r0 < texture.rows; r0 += shelf) {
    int c = 1;
    while (c < texture.cols - 1) {
      const int width = rng.UniformInt(1, 3);
      const int height = rng.UniformInt(shelf / 2, shelf - 2);
      if (rng.Bernoulli(0.85)) {
        FillRect(texture, cv::Rect(c, r0 + 1, width, height), static_cast<float>(rng.Uniform(0.05, 0.9)));
      }
      c += width;
    }
    FillRect(texture, cv::Rect(0, r0, texture.cols, 1), wood);
  }
}

void ScaleRect(cv::Mat& texture, const cv::Rect& rect, float factor) {
  const cv::Rect r = rect & cv::Rect(0, 0, texture.cols, texture.rows);
  if (r.area() > 0) texture(r) *= factor;
}

void FillRect(cv::Mat& texture, const cv::Rect& rect, float value) {
  const cv::Rect r = rect & cv::Rect(0, 0, texture.cols, texture.rows);
  if (r.area() > 0) texture(r).setTo(value);
}

}  // namespace nanotune::sim
