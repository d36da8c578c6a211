#pragma once
// Time and energy of a fine-tuning run on a chip: cycles = MACs / (MAC/cycle) per
// pass kind, with the rates calibrated against the paper's Table II.

#include <cstdint>
#include <vector>

#include "gapmodel/chip.h"
#include "gapmodel/step_cost.h"

namespace nanotune::gapmodel {

// Sustained MAC/cycle of one cluster core per pass kind with hardware floating
// point, and the slowdown of software floating point on chips without FPU. A
// chip's cluster rate is per_core x cluster_cores (/ soft_float_factor).
struct EfficiencyModel {
  MacRates per_core;
  double soft_float_factor = 1;

  // The cluster's rates on `chip`: the chip file's own mac_per_cycle if it has one.
  MacRates ClusterRates(const Chip& chip) const;
};

// Adam's update per trained parameter and optimizer step, in MAC-equivalents: two
// moment updates (5 MACs), bias corrections and the step (1 MAC, a square root and a
// division, ~1 each). Not part of Table II's per-frame counts; timed at the forward rate.
inline constexpr int64_t kAdamMacsPerParameter = 8;

struct RunEstimate {
  int64_t frames = 0;
  int epochs = 0;
  int64_t batch = 0;          // 0: optimizer updates not included
  int64_t optimizer_steps = 0;
  double step_macs = 0;       // training steps, frames x epochs x per-frame MACs
  double optimizer_macs = 0;  // Adam updates
  double cycles = 0;
  double seconds = 0;
  double joules = 0;
  double flight_time_share = 0;  // seconds / the drone's flight time
  double battery_share = 0;      // joules / the battery's energy
};

// Per-frame cycles of one training step.
double StepCycles(const MacCounts& macs, Counting counting, const MacRates& rates);

// `batch` > 0 adds ceil(frames / batch) x epochs Adam updates of the trainable parameters.
RunEstimate EstimateRun(const StepCost& step, int64_t frames, int epochs, int64_t batch, const Chip& chip,
                        const EfficiencyModel& model, Counting counting = Counting::kPaper);

// One measured run: a method's per-frame MACs, the run length and the time observed.
struct TimingObservation {
  MacCounts macs;
  int64_t frames = 0;
  int epochs = 0;
  Chip chip;
  double seconds = 0;
};

struct Calibration {
  EfficiencyModel model;
  std::vector<double> relative_errors;  // (predicted - observed) / observed, per observation
  double max_abs_relative_error = 0;
};

// Least squares on relative errors: for a given soft-float factor the per-core
// cycles/MAC enter linearly (3x3 normal equations); the factor itself is found by a
// golden-section search on its logarithm. Needs observations of at least three
// different MAC mixes; throws std::invalid_argument otherwise.
Calibration Calibrate(const std::vector<TimingObservation>& observations);

}  // namespace nanotune::gapmodel
