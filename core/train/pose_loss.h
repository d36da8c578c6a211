#pragma once
// The network's N x 4 pose output as the geometry module's prediction rows, and the
// L1 pose loss on a batch (eq. 2's distance, geometry::TaskLoss): mean absolute
// difference over (x, y, z, phi), phi taken on the circle, 1 m weighs as 1 rad;
// normalised like PyTorch's nn.L1Loss (mean over the batch and the 4 outputs).

#include <span>

#include "core/geometry/pose4.h"
#include "core/geometry/state_consistency.h"
#include "core/nn/tensor.h"

namespace nanotune::train {

geometry::PoseRows ToPoseRows(const nn::Tensor& predictions);  // [N, 4] -> N x 4
void ToTensor(const geometry::PoseRows& rows, nn::Tensor* out);  // N x 4 -> [N, 4]

// predictions [N, 4], target n for row n; returns the loss and, when grad is not
// null, writes dL/dpredictions [N, 4] (sign of the difference / (4 N); 0 where equal).
double PoseL1Loss(const nn::Tensor& predictions, std::span<const geometry::Pose4d> targets,
                  nn::Tensor* grad);

}  // namespace nanotune::train
