#pragma once
// Paired comparison of two models on the same held-back items (frames or
// state-consistency pairs) with a circular block bootstrap: the items come from one
// flight in time order, and a model's errors on neighbouring frames are strongly
// correlated (a subject who pauses for 3 s gives 12 frames with nearly the same
// error), so resampling single items would understate the spread of the mean and
// pass candidates on noise. Blocks of consecutive items keep that correlation.

#include <cstdint>
#include <span>
#include <vector>

#include <Eigen/Core>

namespace nanotune::data {

struct BootstrapOptions {
  int resamples = 2000;
  double level = 0.90;  // one-sided: lower = the (1 - level) quantile, upper = the level quantile
  int block = 1;        // consecutive items per resampled block (1: the plain bootstrap)
  uint64_t seed = 0;
};

// The mean of one column of differences and its one-sided bounds.
struct BootstrapBound {
  double mean = 0.0;
  double lower = 0.0;  // P(true mean < lower) ~ 1 - level
  double upper = 0.0;  // P(true mean > upper) ~ 1 - level
};

// Bounds for every column of `differences` (rows = items in time order, columns =
// quantities, e.g. the mean error and each output's), all columns from the same
// resampled rows so that they stay paired. Throws std::invalid_argument when there
// are no rows, a value is not finite, or an option is out of range.
std::vector<BootstrapBound> PairedBlockBootstrap(const Eigen::MatrixXd& differences,
                                                 const BootstrapOptions& options);

// The block length for items sampled every `item_interval_s` when errors stay
// correlated over about `correlation_s`: at least 1, at most items / 2.
int BlockLengthFor(double correlation_s, double item_interval_s, int items);

}  // namespace nanotune::data
