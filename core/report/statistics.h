#pragma once
// Summary statistics of repeated runs (folds x subjects): the mean and its
// confidence interval with Student's t, which matters for the paper's small n
// (3 folds, 9 runs), where the normal 1.96 would understate the interval.

#include <span>

namespace nanotune::report {

struct MeanInterval {
  int n = 0;
  double mean = 0.0;
  double stddev = 0.0;       // sample standard deviation (n - 1); 0 when n < 2
  double half_width = 0.0;   // t_{(1+level)/2, n-1} * stddev / sqrt(n); 0 when n < 2
  double lower() const { return mean - half_width; }
  double upper() const { return mean + half_width; }
};

// The two-sided Student's t quantile: the t with P(T <= t) = probability for
// `degrees_of_freedom` > 0 degrees of freedom (e.g. 0.975 gives the 95% interval's
// factor). Throws std::invalid_argument for probability outside (0, 1) or
// degrees_of_freedom <= 0.
double StudentTQuantile(double probability, double degrees_of_freedom);

// The CDF of Student's t distribution, P(T <= t).
double StudentTCdf(double t, double degrees_of_freedom);

// Mean and `level` confidence interval of `values`. n = 1 gives a zero-width
// interval (nothing to estimate the spread from). Throws std::invalid_argument when
// `values` is empty or level is not in (0, 1).
MeanInterval MeanConfidenceInterval(std::span<const double> values, double level = 0.95);

}  // namespace nanotune::report
