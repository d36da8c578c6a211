#include "core/train/pose_loss.h"

#include <cmath>
#include <stdexcept>
#include <string>

namespace nanotune::train {

double PoseL1Loss(const nn::Tensor& predictions, std::span<const geometry::Pose4d> targets,
                  nn::Tensor* grad) {
  const nn::Shape s = predictions.shape();
  if (s.per_sample() != 4 || s.n != static_cast<int>(targets.size())) {
    throw std::invalid_argument("pose loss: predictions " + s.ToString() + " do not match " +
                                std::to_string(targets.size()) + " targets of 4 values");
  }
  if (grad != nullptr) grad->Resize(s);
  const double scale = 1.0 / (4.0 * s.n);
  double sum = 0.0;
  for (int n = 0; n < s.n; ++n) {
    const float* p = predictions.sample(n);
    const auto& t = targets[n];
    const double diff[4] = {p[0] - t.x, p[1] - t.y, p[2] - t.z, geometry::WrapAngle(p[3] - t.phi)};
    for (int k = 0; k < 4; ++k) {
      sum += std::abs(diff[k]);
      if (grad != nullptr) {
        grad->sample(n)[k] = static_cast<float>(((diff[k] > 0) - (diff[k] < 0)) * scale);
      }
    }
  }
  return sum * scale;
}

}  // namespace nanotune::train
