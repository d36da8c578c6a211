#pragma once
// Long reductions over a channel (up to batch x 3,840 values): vectorised float sums
// over fixed blocks of kReductionBlock values, the block sums added in double.
// Accurate to about float epsilon relative to the block size, and the order is fixed,
// so results do not depend on the thread count. (Eigen's cast<double>().sum() would be
// scalar.) Run at the CPU's level (kernel_table.h; channel_kernels_impl.h).

#include <cstdint>

#include "core/nn/internal/kernel_table.h"

namespace nanotune::nn {

// sum x[i]
inline double Sum(const float* x, int64_t n) { return Kernels().sum(x, n); }

// sum (x[i] - c)^2
inline double SumSquaredDeviations(const float* x, float c, int64_t n) {
  return Kernels().sum_squared_deviations(x, c, n);
}

// sum g[i] * (x[i] - c)
inline double SumProductDeviations(const float* g, const float* x, float c, int64_t n) {
  return Kernels().sum_product_deviations(g, x, c, n);
}

}  // namespace nanotune::nn
