#include "core/report/statistics.h"

#include <cmath>
#include <stdexcept>
#include <string>

namespace nanotune::report {
namespace {

// Continued fraction of the regularized incomplete beta function (modified Lentz),
// valid for x < (a + 1) / (a + b + 2).
double BetaContinuedFraction(double a, double b, double x) {
  constexpr double kTiny = 1e-300;
  constexpr double kEpsilon = 1e-15;
  double c = 1.0;
  double d = 1.0 - (a + b) * x / (a + 1.0);
  if (std::abs(d) < kTiny) d = kTiny;
  d = 1.0 / d;
  double result = d;
  for (int m = 1; m <= 500; ++m) {
    const double m2 = 2.0 * m;
    double numerator = m * (b - m) * x / ((a + m2 - 1.0) * (a + m2));
    d = 1.0 + numerator * d;
    if (std::abs(d) < kTiny) d = kTiny;
    c = 1.0 + numerator / c;
    if (std::abs(c) < kTiny) c = kTiny;
    d = 1.0 / d;
    result *= d * c;
    numerator = -(a + m) * (a + b + m) * x / ((a + m2) * (a + m2 + 1.0));
    d = 1.0 + numerator * d;
    if (std::abs(d) < kTiny) d = kTiny;
    c = 1.0 + numerator / c;
    if (std::abs(c) < kTiny) c = kTiny;
    d = 1.0 / d;
    const double delta = d * c;
    result *= delta;
    if (std::abs(delta - 1.0) < kEpsilon) break;
  }
  return result;
}

// I_x(a, b), the regularized incomplete beta function.
double RegularizedIncompleteBeta(double a, double b, double x) {
  if (x <= 0.0) return 0.0;
  if (x >= 1.0) return 1.0;
  const double log_front = std::lgamma(a + b) - std::lgamma(a) - std::lgamma(b) + a * std::log(x) +
                           b * std::log1p(-x);
  const double front = std::exp(log_front);
  if (x < (a + 1.0) / (a + b + 2.0)) return front * BetaContinuedFraction(a, b, x) / a;
  return 1.0 - front * BetaContinuedFraction(b, a, 1.0 - x) / b;
}

}  // namespace

double StudentTCdf(double t, double degrees_of_freedom) {
  const double v = degrees_of_freedom;
  // P(|T| > |t|) = I_{v / (v + t^2)}(v / 2, 1 / 2).
  const double tail = 0.5 * RegularizedIncompleteBeta(0.5 * v, 0.5, v / (v + t * t));
  return t >= 0.0 ? 1.0 - tail : tail;
}

double StudentTQuantile(double probability, double degrees_of_freedom) {
  if (!(probability > 0.0 && probability < 1.0)) {
    throw std::invalid_argument("t quantile probability must be in (0, 1), got " + std::to_string(probability));
  }
  if (!(degrees_of_freedom > 0.0)) {
    throw std::invalid_argument("t distribution needs degrees of freedom > 0, got " +
                                std::to_string(degrees_of_freedom));
  }
  if (probability < 0.5) return -StudentTQuantile(1.0 - probability, degrees_of_freedom);
  // The CDF is monotone: bisection on a bracket that is doubled until it holds the quantile.
  double low = 0.0;
  double high = 1.0;
  while (StudentTCdf(high, degrees_of_freedom) < probability) {
    low = high;
    high *= 2.0;
    if (high > 1e12) return high;
  }
  for (int iteration = 0; iteration < 200 && high - low > 1e-13 * high; ++iteration) {
    const double middle = 0.5 * (low + high);
    (StudentTCdf(middle, degrees_of_freedom) < probability ? low : high) = middle;
  }
  return 0.5 * (low + high);
}

MeanInterval MeanConfidenceInterval(std::span<const double> values, double level) {
  if (values.empty()) throw std::invalid_argument("a confidence interval needs at least one value");
  if (!(level > 0.0 && level < 1.0)) {
    throw std::invalid_argument("confidence level must be in (0, 1), got " + std::to_string(level));
  }
  MeanInterval result;
  result.n = static_cast<int>(values.size());
  double sum = 0.0;
  for (double v : values) sum += v;
  result.mean = sum / result.n;
  if (result.n < 2) return result;
  double squares = 0.0;
  for (double v : values) squares += (v - result.mean) * (v - result.mean);
  result.stddev = std::sqrt(squares / (result.n - 1));
  const double t = StudentTQuantile(0.5 * (1.0 + level), result.n - 1);
  result.half_width = t * result.stddev / std::sqrt(static_cast<double>(result.n));
  return result;
}

}  // namespace nanotune::report
