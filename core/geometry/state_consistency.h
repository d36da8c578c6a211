#pragma once
// The losses of the paper's eqs. 1-3 on 4-DOF poses, with gradients with respect to
// the network's predictions, ready for the backward pass.
//
// Conventions (all poses are Pose4d, T = Trans(x, y, z) * Rz(phi)):
//   prediction_i       pose of the subject H*_i in the drone frame D_i (network output).
//   odometry_ij        pose of D_j in D_i (D_i^-1 * D_j): the drone's motion from i to j.
//   subject_motion_ij  pose of H_j in H_i (H_i^-1 * H_j): the subject's motion from i to j;
//                      the identity when the subject is unknown / assumed still.
// For a perfect prediction, prediction_i^-1 * odometry_ij * prediction_j equals
// H_i^-1 D_i D_i^-1 D_j D_j^-1 H_j = subject_motion_ij, so the residual vanishes. (The
// paper writes the target as T^{H_j}_{H_i}; with its "B w.r.t. A" reading that would be
// the inverse, which would not vanish for perfect data: we use the consistent one.)
//
// Distances are L1 on (x, y, z, phi) with the angle difference wrapped to (-pi, pi]:
// 1 m weighs as 1 rad. The batch losses average over frames (task) or pairs (state
// consistency) and, by default, over the four outputs too, like PyTorch's nn.L1Loss
// and train::PoseL1Loss, so that either task loss combines with L_sc at lambda_sc = 1
// in the same balance; L1Reduction::kSumOverOutputs sums the four instead (4x larger).

#include <span>
#include <vector>

#include <Eigen/Core>
#include <ceres/autodiff_cost_function.h>

#include "core/geometry/pose4.h"

namespace nanotune::geometry {

// a - b as a 4-vector, phi difference wrapped. Works for double and ceres::Jet.
template <typename T>
Eigen::Matrix<T, 4, 1> PoseDifference(const Pose4<T>& a, const Pose4<T>& b) {
  return {a.x - b.x, a.y - b.y, a.z - b.z, WrapAngle(a.phi - b.phi)};
}

// Eq. 3 for one pair, as a Ceres functor: parameter blocks are the two predictions
// (x, y, z, phi each), the residual is the 4-DOF difference between
// prediction_i^-1 * odometry_ij * prediction_j and subject_motion_ij.
class StateConsistencyResidual {
 public:
  StateConsistencyResidual(const Pose4d& odometry_ij, const Pose4d& subject_motion_ij)
      : odometry_ij_(odometry_ij), subject_motion_ij_(subject_motion_ij) {}

  template <typename T>
  bool operator()(const T* prediction_i, const T* prediction_j, T* residual) const {
    const Pose4<T> p_i{prediction_i[0], prediction_i[1], prediction_i[2], prediction_i[3]};
    const Pose4<T> p_j{prediction_j[0], prediction_j[1], prediction_j[2], prediction_j[3]};
    const Pose4<T> composed = p_i.Inverse().Compose(odometry_ij_.Cast<T>()).Compose(p_j);
    const Eigen::Matrix<T, 4, 1> r = PoseDifference(composed, subject_motion_ij_.Cast<T>());
    for (int k = 0; k < 4; ++k) residual[k] = r[k];
    return true;
  }

  using AutoDiff = ceres::AutoDiffCostFunction<StateConsistencyResidual, 4, 4, 4>;
  // The caller owns the returned cost function.
  static AutoDiff* Create(const Pose4d& odometry_ij, const Pose4d& subject_motion_ij) {
    return new AutoDiff(new StateConsistencyResidual(odometry_ij, subject_motion_ij));
  }

 private:
  Pose4d odometry_ij_;
  Pose4d subject_motion_ij_;
};

// One pair evaluated through AutoDiffCostFunction::Evaluate.
struct PairConsistency {
  Eigen::Vector4d residual = Eigen::Vector4d::Zero();
  Eigen::Matrix4d jacobian_i = Eigen::Matrix4d::Zero();  // d residual / d prediction_i
  Eigen::Matrix4d jacobian_j = Eigen::Matrix4d::Zero();  // d residual / d prediction_j
  double l1 = 0.0;                                       // sum |residual|
  // d l1 / d prediction = J^T sign(residual) (sign(0) = 0, a valid subgradient).
  Eigen::Vector4d gradient_i = Eigen::Vector4d::Zero();
  Eigen::Vector4d gradient_j = Eigen::Vector4d::Zero();
};

PairConsistency EvaluateStateConsistency(const Pose4d& prediction_i, const Pose4d& prediction_j,
                                         const Pose4d& odometry_ij,
                                         const Pose4d& subject_motion_ij = Pose4d::Identity());

// Predictions of a batch, one row (x, y, z, phi) per frame; row-major like the
// network's N x 4 output.
using PoseRows = Eigen::Matrix<double, Eigen::Dynamic, 4, Eigen::RowMajor>;

PoseRows ToRows(std::span<const Pose4d> poses);
Pose4d RowPose(const PoseRows& rows, Eigen::Index row);

// A state-consistency pair (eq. 3); i and j index rows of the prediction batch.
struct PosePair {
  int i = 0;
  int j = 0;
  Pose4d odometry_ij;
  Pose4d subject_motion_ij = Pose4d::Identity();
};

// A task-loss item (eq. 2); frame indexes a row of the prediction batch.
struct TaskTarget {
  int frame = 0;
  Pose4d target;
};

// A loss value and its gradient with respect to every prediction row (rows that no
// term touches get zeros), the same shape as the predictions.
struct LossAndGradient {
  double value = 0.0;
  PoseRows gradient;
};

// How the four absolute differences of a frame or pair are reduced.
enum class L1Reduction {
  kMeanOverOutputs,  // (|dx| + |dy| + |dz| + |dphi|) / 4, as nn.L1Loss
  kSumOverOutputs,   // |dx| + |dy| + |dz| + |dphi|
};

// Eq. 3: mean over pairs of the L1 residual. An empty pair set gives 0.
LossAndGradient StateConsistencyLoss(const PoseRows& predictions, std::span<const PosePair> pairs,
                                     L1Reduction reduction = L1Reduction::kMeanOverOutputs);

// Eq. 2: mean over targets of the L1 of prediction - target (phi wrapped). Empty -> 0.
LossAndGradient TaskLoss(const PoseRows& predictions, std::span<const TaskTarget> targets,
                         L1Reduction reduction = L1Reduction::kMeanOverOutputs);

// Eq. 1: L = L_task + lambda_sc * L_sc, gradients combined the same way. Both must
// have the predictions' shape (as returned by the two functions above).
LossAndGradient TotalLoss(const LossAndGradient& task, const LossAndGradient& state_consistency,
                          double lambda_sc = 1.0);

// Eq. 2's propagated target: the subject's pose in D_j, known at i and carried to j
// by the drone's odometry while the subject stands still:
// target_j = (D_j <- D_i) * label_i = odometry_ij^-1 * label_i.
Pose4d PropagateStillTarget(const Pose4d& label_i, const Pose4d& odometry_ij);

// The drone's motion from frame i to frame j from per-frame poses of D in a common
// frame (odometry O or motion-capture W): D_i^-1 * D_j.
inline Pose4d RelativeMotion(const Pose4d& pose_i, const Pose4d& pose_j) {
  return pose_i.Between(pose_j);
}

// How well a predicted trajectory agrees with the drone's odometry, pair by pair
// (e.g. the daemon checking a live model). Statistics are over pairs.
struct ConsistencyStats {
  int pairs = 0;
  Eigen::Vector4d mean_abs = Eigen::Vector4d::Zero();  // mean |residual| per component
  Eigen::Vector4d rms = Eigen::Vector4d::Zero();       // sqrt(mean residual^2)
  Eigen::Vector4d max_abs = Eigen::Vector4d::Zero();
  double mean_l1 = 0.0;  // mean over pairs of the summed |residual| (= mean_abs.sum())
};

ConsistencyStats CheckTrajectoryConsistency(const PoseRows& predictions,
                                            std::span<const PosePair> pairs);

// Pairs (k, k + lag) over a trajectory with per-frame drone poses (D in O), subject
// assumed still. Throws std::invalid_argument when lag < 1.
std::vector<PosePair> LagPairs(std::span<const Pose4d> drone_poses, int lag);

}  // namespace nanotune::geometry
