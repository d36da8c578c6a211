#include "gapmodel/time_model.h"

#include <algorithm>
#include <array>
#include <cassert>
#include <cmath>
#include <stdexcept>

namespace nanotune::gapmodel {

MacRates EfficiencyModel::ClusterRates(const Chip& chip) const {
  if (chip.mac_per_cycle) return *chip.mac_per_cycle;
  const double scale = chip.cluster_cores / (chip.has_fpu() ? 1.0 : soft_float_factor);
  return {per_core.forward * scale, per_core.input_grad * scale, per_core.weight_grad * scale};
}

double StepCycles(const MacCounts& macs, Counting counting, const MacRates& rates) {
  return macs.ForwardPass() / rates.forward + macs.InputGradPass(counting) / rates.input_grad +
         macs.WeightGradPass() / rates.weight_grad;
}

RunEstimate EstimateRun(const StepCost& step, int64_t frames, int epochs, int64_t batch, const Chip& chip,
                        const EfficiencyModel& model, Counting counting) {
  if (frames <= 0) throw std::invalid_argument("fine-tuning set size must be > 0, got " + std::to_string(frames));
  if (epochs <= 0) throw std::invalid_argument("epochs must be > 0, got " + std::to_string(epochs));
  if (batch < 0) throw std::invalid_argument("batch size must be > 0, got " + std::to_string(batch));
  const MacRates rates = model.ClusterRates(chip);
  RunEstimate run;
  run.frames = frames;
  run.epochs = epochs;
  run.batch = batch;
  const double frame_steps = static_cast<double>(frames) * epochs;
  run.step_macs = frame_steps * step.macs.Total(counting);
  run.cycles = frame_steps * StepCycles(step.macs, counting, rates);
  if (batch > 0) {
    run.optimizer_steps = (frames + batch - 1) / batch * epochs;
    run.optimizer_macs = static_cast<double>(run.optimizer_steps) * step.trainable_params * kAdamMacsPerParameter;
    run.cycles += run.optimizer_macs / rates.forward;
  }
  run.seconds = run.cycles / chip.cluster_clock_hz;
  run.joules = run.seconds * chip.power_watts;
  run.flight_time_share = run.seconds / chip.flight_seconds;
  run.battery_share = run.joules / chip.battery_joules;
  return run;
}

namespace {

using Vec3 = std::array<double, 3>;

double Dot(const Vec3& a, const Vec3& b) { return a[0] * b[0] + a[1] * b[1] + a[2] * b[2]; }

// Per-core cycles per frame-MAC coefficient row of one observation: predicted
// seconds = row . (cycles per MAC per core) for the given soft-float factor.
Vec3 PredictionRow(const TimingObservation& o, double soft_float_factor) {
  const double scale = static_cast<double>(o.frames) * o.epochs * (o.chip.has_fpu() ? 1.0 : soft_float_factor) /
                       (o.chip.cluster_cores * o.chip.cluster_clock_hz);
  return {o.macs.ForwardPass() * scale, o.macs.InputGradPass(Counting::kPaper) * scale,
          o.macs.WeightGradPass() * scale};
}

// Solves A x = b for a 3x3 system by Gaussian elimination with partial pivoting;
// returns false if A is singular.
bool Solve3(std::array<Vec3, 3> a, Vec3 b, Vec3& x) {
  for (int col = 0; col < 3; ++col) {
    int pivot = col;
    for (int r = col + 1; r < 3; ++r) {
      if (std::abs(a[r][col]) > std::abs(a[pivot][col])) pivot = r;
    }
    if (std::abs(a[pivot][col]) < 1e-12 * (std::abs(a[0][0]) + std::abs(a[1][1]) + std::abs(a[2][2]))) return false;
    std::swap(a[col], a[pivot]);
    std::swap(b[col], b[pivot]);
    for (int r = col + 1; r < 3; ++r) {
      const double f = a[r][col] / a[col][col];
      for (int c = col; c < 3; ++c) a[r][c] -= f * a[col][c];
      b[r] -= f * b[col];
    }
  }
  for (int r = 2; r >= 0; --r) {
    double sum = b[r];
    for (int c = r + 1; c < 3; ++c) sum -= a[r][c] * x[c];
    x[r] = sum / a[r][r];
  }
  return true;
}

struct Fit {
  Vec3 cycles_per_mac{};
  double squared_error = 0;
  bool ok = false;
};

// Best per-core cycles/MAC for a fixed soft-float factor: minimises the sum of
// squared relative errors, sum_j (row_j . c / t_j - 1)^2, which is linear in c.
Fit FitForFactor(const std::vector<TimingObservation>& obs, double soft_float_factor) {
  std::array<Vec3, 3> normal{};
  Vec3 rhs{};
  for (const auto& o : obs) {
    Vec3 row = PredictionRow(o, soft_float_factor);
    for (double& v : row) v /= o.seconds;
    for (int r = 0; r < 3; ++r) {
      rhs[r] += row[r];
      for (int c = 0; c < 3; ++c) normal[r][c] += row[r] * row[c];
    }
  }
  Fit fit;
  fit.ok = Solve3(normal, rhs, fit.cycles_per_mac);
  if (!fit.ok) return fit;
  for (const auto& o : obs) {
    const double predicted = Dot(PredictionRow(o, soft_float_factor), fit.cycles_per_mac);
    fit.squared_error += std::pow(predicted / o.seconds - 1, 2);
  }
  return fit;
}

}  // namespace

Calibration Calibrate(const std::vector<TimingObservation>& obs) {
  if (obs.size() < 3) throw std::invalid_argument("calibration needs at least 3 timing observations");
  bool any_soft_float = false;
  for (const auto& o : obs) {
    if (!(o.seconds > 0)) throw std::invalid_argument("calibration: observed time must be > 0");
    any_soft_float = any_soft_float || !o.chip.has_fpu();
  }
  double best_factor = 1;
  if (any_soft_float) {
    // Golden-section search over log(factor) in [0, log 1000]; the error is unimodal
    // in the factor because it only scales the soft-float rows.
    const double phi = (std::sqrt(5.0) - 1) / 2;
    double lo = 0, hi = std::log(1000.0);
    auto error = [&](double log_factor) {
      const Fit fit = FitForFactor(obs, std::exp(log_factor));
      return fit.ok ? fit.squared_error : INFINITY;
    };
    double x1 = hi - phi * (hi - lo), x2 = lo + phi * (hi - lo);
    double e1 = error(x1), e2 = error(x2);
    for (int iteration = 0; iteration < 200 && hi - lo > 1e-12; ++iteration) {
      if (e1 < e2) {
        hi = x2, x2 = x1, e2 = e1, x1 = hi - phi * (hi - lo), e1 = error(x1);
      } else {
        lo = x1, x1 = x2, e1 = e2, x2 = lo + phi * (hi - lo), e2 = error(x2);
      }
    }
    best_factor = std::exp((lo + hi) / 2);
  }
  const Fit fit = FitForFactor(obs, best_factor);
  if (!fit.ok) {
    throw std::invalid_argument("calibration: the observations do not separate forward, input-gradient and "
                                "weight-gradient MACs (need at least three different MAC mixes)");
  }
  for (double c : fit.cycles_per_mac) {
    if (!(c > 0)) throw std::invalid_argument("calibration: a fitted cycles/MAC is not positive");
  }
  Calibration calibration;
  calibration.model.per_core = {1 / fit.cycles_per_mac[0], 1 / fit.cycles_per_mac[1], 1 / fit.cycles_per_mac[2]};
  calibration.model.soft_float_factor = best_factor;
  for (const auto& o : obs) {
    const double predicted = Dot(PredictionRow(o, best_factor), fit.cycles_per_mac);
    const double relative = predicted / o.seconds - 1;
    calibration.relative_errors.push_back(relative);
    calibration.max_abs_relative_error = std::max(calibration.max_abs_relative_error, std::abs(relative));
  }
  return calibration;
}

}  // namespace nanotune::gapmodel
