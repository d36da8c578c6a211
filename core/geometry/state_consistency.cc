#include "core/geometry/state_consistency.h"

#include <cassert>
#include <cmath>
#include <memory>
#include <stdexcept>
#include <string>

namespace nanotune::geometry {
namespace {

Eigen::Vector4d Sign(const Eigen::Vector4d& v) {
  return v.unaryExpr([](double e) { return e > 0.0 ? 1.0 : (e < 0.0 ? -1.0 : 0.0); });
}

void CheckRow(const PoseRows& predictions, int row, const char* what) {
  if (row < 0 || row >= predictions.rows()) {
    throw std::invalid_argument(std::string(what) + " index " + std::to_string(row) +
                                " is outside the batch of " +
                                std::to_string(predictions.rows()) + " predictions");
  }
}

PairConsistency EvaluatePair(const PoseRows& predictions, const PosePair& pair) {
  CheckRow(predictions, pair.i, "state-consistency pair first");
  CheckRow(predictions, pair.j, "state-consistency pair second");
  return EvaluateStateConsistency(RowPose(predictions, pair.i), RowPose(predictions, pair.j),
                                  pair.odometry_ij, pair.subject_motion_ij);
}

double OutputScale(L1Reduction reduction) {
  return reduction == L1Reduction::kMeanOverOutputs ? 0.25 : 1.0;
}

}  // namespace

PairConsistency EvaluateStateConsistency(const Pose4d& prediction_i, const Pose4d& prediction_j,
                                         const Pose4d& odometry_ij,
                                         const Pose4d& subject_motion_ij) {
  const std::unique_ptr<StateConsistencyResidual::AutoDiff> cost(
      StateConsistencyResidual::Create(odometry_ij, subject_motion_ij));
  const Eigen::Vector4d p_i = prediction_i.Vector();
  const Eigen::Vector4d p_j = prediction_j.Vector();
  const double* parameters[2] = {p_i.data(), p_j.data()};
  // Ceres writes Jacobians row-major: jacobians[block][row * block_size + col].
  Eigen::Matrix<double, 4, 4, Eigen::RowMajor> j_i;
  Eigen::Matrix<double, 4, 4, Eigen::RowMajor> j_j;
  double* jacobians[2] = {j_i.data(), j_j.data()};
  PairConsistency out;
  const bool ok = cost->Evaluate(parameters, out.residual.data(), jacobians);
  assert(ok);
  (void)ok;
  out.jacobian_i = j_i;
  out.jacobian_j = j_j;
  out.l1 = out.residual.lpNorm<1>();
  const Eigen::Vector4d sign = Sign(out.residual);
  out.gradient_i = out.jacobian_i.transpose() * sign;
  out.gradient_j = out.jacobian_j.transpose() * sign;
  return out;
}

PoseRows ToRows(std::span<const Pose4d> poses) {
  PoseRows rows(static_cast<Eigen::Index>(poses.size()), 4);
  for (size_t k = 0; k < poses.size(); ++k) rows.row(k) = poses[k].Vector().transpose();
  return rows;
}

Pose4d RowPose(const PoseRows& rows, Eigen::Index row) {
  return Pose4d{rows(row, 0), rows(row, 1), rows(row, 2), rows(row, 3)};
}

LossAndGradient StateConsistencyLoss(const PoseRows& predictions, std::span<const PosePair> pairs,
                                     L1Reduction reduction) {
  LossAndGradient out{0.0, PoseRows::Zero(predictions.rows(), 4)};
  if (pairs.empty()) return out;
  const double scale = OutputScale(reduction) / static_cast<double>(pairs.size());
  for (const PosePair& pair : pairs) {
    const PairConsistency e = EvaluatePair(predictions, pair);
    out.value += scale * e.l1;
    out.gradient.row(pair.i) += scale * e.gradient_i.transpose();
    out.gradient.row(pair.j) += scale * e.gradient_j.transpose();
  }
  return out;
}

LossAndGradient TaskLoss(const PoseRows& predictions, std::span<const TaskTarget> targets,
                         L1Reduction reduction) {
  LossAndGradient out{0.0, PoseRows::Zero(predictions.rows(), 4)};
  if (targets.empty()) return out;
  const double scale = OutputScale(reduction) / static_cast<double>(targets.size());
  for (const TaskTarget& t : targets) {
    CheckRow(predictions, t.frame, "task target frame");
    const Eigen::Vector4d r = PoseDifference(RowPose(predictions, t.frame), t.target);
    out.value += scale * r.lpNorm<1>();
    // d wrap(a - b) / d a = 1 away from the wrap point, so the gradient is sign(r).
    out.gradient.row(t.frame) += scale * Sign(r).transpose();
  }
  return out;
}

LossAndGradient TotalLoss(const LossAndGradient& task, const LossAndGradient& state_consistency,
                          double lambda_sc) {
  if (task.gradient.rows() != state_consistency.gradient.rows()) {
    throw std::invalid_argument("TotalLoss: task gradient has " +
                                std::to_string(task.gradient.rows()) +
                                " rows but state-consistency gradient has " +
                                std::to_string(state_consistency.gradient.rows()));
  }
  return LossAndGradient{task.value + lambda_sc * state_consistency.value,
                         task.gradient + lambda_sc * state_consistency.gradient};
}

Pose4d PropagateStillTarget(const Pose4d& label_i, const Pose4d& odometry_ij) {
  return odometry_ij.Inverse().Compose(label_i);
}

ConsistencyStats CheckTrajectoryConsistency(const PoseRows& predictions,
                                            std::span<const PosePair> pairs) {
  ConsistencyStats stats;
  stats.pairs = static_cast<int>(pairs.size());
  if (pairs.empty()) return stats;
  Eigen::Vector4d sum_sq = Eigen::Vector4d::Zero();
  for (const PosePair& pair : pairs) {
    const PairConsistency e = EvaluatePair(predictions, pair);
    const Eigen::Vector4d a = e.residual.cwiseAbs();
    stats.mean_abs += a;
    sum_sq += e.residual.cwiseAbs2();
    stats.max_abs = stats.max_abs.cwiseMax(a);
  }
  const double n = static_cast<double>(pairs.size());
  stats.mean_abs /= n;
  stats.rms = (sum_sq / n).cwiseSqrt();
  stats.mean_l1 = stats.mean_abs.sum();
  return stats;
}

std::vector<PosePair> LagPairs(std::span<const Pose4d> drone_poses, int lag) {
  if (lag < 1) {
    throw std::invalid_argument("LagPairs: lag must be >= 1, got " + std::to_string(lag));
  }
  std::vector<PosePair> pairs;
  for (int k = 0; k + lag < static_cast<int>(drone_poses.size()); ++k) {
    pairs.push_back(PosePair{k, k + lag, RelativeMotion(drone_poses[k], drone_poses[k + lag]),
                             Pose4d::Identity()});
  }
  return pairs;
}

}  // namespace nanotune::geometry
