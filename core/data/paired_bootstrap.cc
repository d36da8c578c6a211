#include "core/data/paired_bootstrap.h"

#include <algorithm>
#include <cmath>
#include <stdexcept>
#include <string>

#include "core/data/augmentation.h"

namespace nanotune::data {
namespace {

// The q-quantile of sorted values, linear between order statistics.
double Quantile(const std::vector<double>& sorted, double q) {
  const double position = q * static_cast<double>(sorted.size() - 1);
  const size_t below = static_cast<size_t>(std::floor(position));
  const size_t above = std::min(sorted.size() - 1, below + 1);
  const double weight = position - static_cast<double>(below);
  return sorted[below] + weight * (sorted[above] - sorted[below]);
}

}  // namespace

std::vector<BootstrapBound> PairedBlockBootstrap(const Eigen::MatrixXd& differences,
                                                 const BootstrapOptions& options) {
  const int n = static_cast<int>(differences.rows());
  const int columns = static_cast<int>(differences.cols());
  if (n < 1 || columns < 1) throw std::invalid_argument("paired bootstrap: no items to compare");
  if (!differences.allFinite()) throw std::invalid_argument("paired bootstrap: a difference is not finite");
  if (options.resamples < 10) {
    throw std::invalid_argument("paired bootstrap: resamples must be >= 10, got " + std::to_string(options.resamples));
  }
  if (!(options.level > 0.5 && options.level < 1.0)) {
    throw std::invalid_argument("paired bootstrap: level must be in (0.5, 1), got " + std::to_string(options.level));
  }
  if (options.block < 1) {
    throw std::invalid_argument("paired bootstrap: block must be >= 1, got " + std::to_string(options.block));
  }
  const int block = std::min(options.block, n);
  const int blocks = (n + block - 1) / block;  // the last block is cut so that a resample has n rows
  std::vector<std::vector<double>> means(columns, std::vector<double>(options.resamples));
  SeededRandom random(options.seed);
  Eigen::VectorXd sum(columns);
  for (int r = 0; r < options.resamples; ++r) {
    sum.setZero();
    int taken = 0;
    for (int b = 0; b < blocks; ++b) {
      const int start = random.UniformInt(n);
      for (int k = 0; k < block && taken < n; ++k, ++taken) sum += differences.row((start + k) % n).transpose();
    }
    for (int c = 0; c < columns; ++c) means[c][r] = sum[c] / n;
  }
  std::vector<BootstrapBound> bounds(columns);
  for (int c = 0; c < columns; ++c) {
    std::sort(means[c].begin(), means[c].end());
    bounds[c].mean = differences.col(c).mean();
    bounds[c].lower = Quantile(means[c], 1.0 - options.level);
    bounds[c].upper = Quantile(means[c], options.level);
  }
  return bounds;
}

int BlockLengthFor(double correlation_s, double item_interval_s, int items) {
  if (items < 2 || !(item_interval_s > 0.0) || !(correlation_s > 0.0)) return 1;
  const int length = static_cast<int>(std::lround(correlation_s / item_interval_s));
  return std::clamp(length, 1, std::max(1, items / 2));
}

}  // namespace nanotune::data
