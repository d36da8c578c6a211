#pragma once
// The L1 pose loss of the paper (eq. 2's distance): mean absolute difference over
// (x, y, z, phi), with the phi difference taken on the circle; 1 m weighs as 1 rad.
// Normalised like PyTorch's nn.L1Loss: mean over the batch and the 4 outputs.

#include <span>

#include "core/geometry/pose4.h"
#include "core/nn/tensor.h"

namespace nanotune::train {

// predictions [N, 4]; returns the loss and, when grad is not null, writes
// dL/dpredictions [N, 4] (sign of the difference / (4 N); 0 where equal).
double PoseL1Loss(const nn::Tensor& predictions, std::span<const geometry::Pose4d> targets,
                  nn::Tensor* grad);

}  // namespace nanotune::train
