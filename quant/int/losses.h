#pragma once
// The paper's losses in fixed point (docs/quant.md, "Losses"): the L1 task loss
// (eq. 2) and the state-consistency loss (eq. 3) on Q16 poses, with integer sine
// and cosine, and their gradients with respect to the network outputs.

#include <array>
#include <cstdint>
#include <span>
#include <vector>

namespace nanotune::quant {

// x, y, z, phi in Q16 (metres, radians).
using PoseQ16 = std::array<int32_t, 4>;

struct TaskTargetQ {
  int row = 0;  // row of the prediction batch
  PoseQ16 target;
};

struct PairQ {
  int i = 0, j = 0;  // rows of the prediction batch
  PoseQ16 odometry_ij;
  PoseQ16 subject_motion_ij;
};

// Eq. 3 for one pair: residual (Q16) and Jacobians d residual / d prediction (Q30,
// row-major 4 x 4: jacobian[r * 4 + k] = d residual_r / d prediction_k).
struct PairResidualQ {
  std::array<int32_t, 4> residual;
  std::array<int64_t, 16> jacobian_i;  // int64: the phi column grows with the residual
  std::array<int64_t, 16> jacobian_j;
};
PairResidualQ StateConsistencyResidualQ(const PoseQ16& prediction_i, const PoseQ16& prediction_j,
                                        const PoseQ16& odometry_ij, const PoseQ16& subject_motion_ij);

// Loss sum (Q16, before any weighting) and the gradient with respect to the
// predictions: grad[row * 4 + k] (int64) at exponent `grad_exp`, accumulated into
// `grad` (sized rows * 4). The weight is a Q30 fraction (weight_q30 * 2^-30).
struct LossAccumulator {
  int64_t task_l1_sum_q16 = 0;  // sum over targets and outputs of |r|
  int64_t sc_l1_sum_q16 = 0;    // sum over pairs and outputs of |r|
};
inline constexpr int kLossGradientExponent = -40;  // Q30 weight x Q30 Jacobian, shifted by 20

// A target carried from a task target's frame to a nearby frame (the float path's
// train::CarriedErrorTargets): start + (target - source), where start and source are
// the start model's predictions at the two frames; x, y, z summed in int64 and
// saturated to int32, phi wrapped to (-pi, pi] after each step as the float rule does.
PoseQ16 CarriedTargetQ(const PoseQ16& start, const PoseQ16& source, const PoseQ16& target);

void AddTaskLoss(std::span<const int32_t> predictions, std::span<const TaskTargetQ> targets, int64_t weight_q30,
                 std::span<int64_t> grad, LossAccumulator* loss);
void AddStateConsistencyLoss(std::span<const int32_t> predictions, std::span<const PairQ> pairs,
                             int64_t weight_q30, std::span<int64_t> grad, LossAccumulator* loss);

}  // namespace nanotune::quant
