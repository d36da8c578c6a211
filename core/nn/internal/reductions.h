#pragma once
// Long reductions over a channel (up to batch x 3,840 values): vectorised float sums
// over fixed blocks, the block sums added in double. Accurate to about float epsilon
// relative to the block size, and the order is fixed, so results do not depend on
// the thread count. (Eigen's cast<double>().sum() would be scalar.)

#include <algorithm>
#include <cstdint>

#include <Eigen/Core>

namespace nanotune::nn {

inline constexpr int64_t kReductionBlock = 512;

// sum_i f(block)[i], where f maps (pointer offset, length) to an Eigen float array expression.
template <typename BlockFn>
double BlockedSum(int64_t n, const BlockFn& block_sum) {
  double total = 0.0;
  for (int64_t i = 0; i < n; i += kReductionBlock) {
    total += static_cast<double>(block_sum(i, std::min(kReductionBlock, n - i)));
  }
  return total;
}

// sum x[i]
inline double Sum(const float* x, int64_t n) {
  return BlockedSum(n, [x](int64_t i, int64_t len) { return Eigen::Map<const Eigen::ArrayXf>(x + i, len).sum(); });
}

// sum (x[i] - c)^2
inline double SumSquaredDeviations(const float* x, float c, int64_t n) {
  return BlockedSum(n, [x, c](int64_t i, int64_t len) {
    return (Eigen::Map<const Eigen::ArrayXf>(x + i, len) - c).square().sum();
  });
}

// sum g[i] * (x[i] - c)
inline double SumProductDeviations(const float* g, const float* x, float c, int64_t n) {
  return BlockedSum(n, [g, x, c](int64_t i, int64_t len) {
    return (Eigen::Map<const Eigen::ArrayXf>(g + i, len) * (Eigen::Map<const Eigen::ArrayXf>(x + i, len) - c)).sum();
  });
}

}  // namespace nanotune::nn
