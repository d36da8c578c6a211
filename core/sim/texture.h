#pragma once
// Procedural albedo textures (CV_32F, values ~0..1) for room faces and furniture.
// Every function draws its randomness from the Rng it is given.

#include <opencv2/core.hpp>

#include "core/sim/random.h"

namespace nanotune::sim {

// Smooth noise in [-1, 1] with features about `cell` texels wide (bilinearly
// interpolated random lattice), summed over `octaves` halving the cell each time.
cv::Mat FractalNoise(cv::Size size, float cell, int octaves, Rng& rng);

// Adds `amplitude` * noise to a texture in place.
void AddNoise(cv::Mat& texture, float cell, int octaves, float amplitude, Rng& rng);

// Floor boards along the texture's columns: `board` texels wide, each with its
// own brightness around `albedo`, wood grain and dark gaps.
void PaintPlanks(cv::Mat& texture, float albedo, int board, float jitter, bool grain, Rng& rng);

// Square tiles of `tile` texels with grout lines of `grout` albedo; tile
// brightness varies by `jitter`.
void PaintTiles(cv::Mat& texture, float albedo, float grout, int tile, float jitter, Rng& rng);

// Two-colour checkerboard of `square` texels.
void PaintChecker(cv::Mat& texture, float albedo_a, float albedo_b, int square);

// Vertical folds (a curtain): brightness modulated along the columns.
void PaintCurtain(cv::Mat& texture, float albedo, float fold_texels, Rng& rng);

// A rectangle of random content (a poster or picture): blocks, stripes or noise.
void PaintPoster(cv::Mat& texture, const cv::Rect& rect, Rng& rng);

// Rows of book spines (a shelf front): vertical stripes of random albedo between
// darker shelf boards every `shelf` texels.
void PaintBookshelf(cv::Mat& texture, int shelf, Rng& rng);

// Multiplies a rectangle (clipped to the texture) by `factor`.
void ScaleRect(cv::Mat& texture, const cv::Rect& rect, float factor);
// Sets a rectangle (clipped to the texture) to `value`.
void FillRect(cv::Mat& texture, const cv::Rect& rect, float value);

}  // namespace nanotune::sim
