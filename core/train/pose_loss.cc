#include "core/train/pose_loss.h"

#include <stdexcept>
#include <string>
#include <vector>

namespace nanotune::train {

geometry::PoseRows ToPoseRows(const nn::Tensor& predictions) {
  const nn::Shape s = predictions.shape();
  if (s.per_sample() != 4) throw std::invalid_argument("pose predictions must be [N, 4], got " + s.ToString());
  geometry::PoseRows rows(s.n, 4);
  for (int n = 0; n < s.n; ++n) {
    for (int k = 0; k < 4; ++k) rows(n, k) = predictions.sample(n)[k];
  }
  return rows;
}

void ToTensor(const geometry::PoseRows& rows, nn::Tensor* out) {
  out->Resize(nn::Shape{static_cast<int>(rows.rows()), 4, 1, 1});
  for (int n = 0; n < rows.rows(); ++n) {
    for (int k = 0; k < 4; ++k) out->sample(n)[k] = static_cast<float>(rows(n, k));
  }
}

double PoseL1Loss(const nn::Tensor& predictions, std::span<const geometry::Pose4d> targets, nn::Tensor* grad) {
  const nn::Shape s = predictions.shape();
  if (s.per_sample() != 4 || s.n != static_cast<int>(targets.size())) {
    throw std::invalid_argument("pose loss: predictions " + s.ToString() + " do not match " +
                                std::to_string(targets.size()) + " targets of 4 values");
  }
  std::vector<geometry::TaskTarget> task(targets.size());
  for (size_t n = 0; n < targets.size(); ++n) task[n] = {static_cast<int>(n), targets[n]};
  const geometry::LossAndGradient loss = geometry::TaskLoss(ToPoseRows(predictions), task);
  if (grad != nullptr) ToTensor(loss.gradient, grad);
  return loss.value;
}

}  // namespace nanotune::train
