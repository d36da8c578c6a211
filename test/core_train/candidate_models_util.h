#pragma once
// Candidates whose errors are known by construction, for the check's tests: copies of
// a model whose pose head's bias moves one output. Moving an output by the median of
// its errors minimises its L1 error (the median minimises the sum of absolute
// deviations), so that copy is better in that output and equal in the others.

#include <algorithm>
#include <stdexcept>
#include <vector>

#include "core/data/flight.h"
#include "core/geometry/state_consistency.h"
#include "core/nn/model.h"
#include "core/nn/network.h"
#include "core/train/finetune.h"

namespace nanotune::train {

// The last layer with a bias of 4 values: the pose head.
inline nn::Tensor& HeadBias(nn::Model& model) {
  for (auto it = model.layers.rbegin(); it != model.layers.rend(); ++it) {
    if (it->bias.size() == 4) return it->bias;
  }
  throw std::logic_error("no 4-output head");
}
inline nn::Tensor& HeadWeight(nn::Model& model) {
  for (auto it = model.layers.rbegin(); it != model.layers.rend(); ++it) {
    if (it->bias.size() == 4) return it->weight;
  }
  throw std::logic_error("no 4-output head");
}

// The median over `frames` of label - prediction for `output` (x = 0, ... phi = 3).
inline double MedianError(const nn::Model& model, const data::Flight& flight, const std::vector<int>& frames, int output) {
  nn::Network network(model);
  const std::vector<geometry::Pose4d> poses = PredictFrames(network, flight, frames);
  std::vector<double> errors;
  for (size_t k = 0; k < frames.size(); ++k) {
    errors.push_back(geometry::PoseDifference(*flight.samples[frames[k]].label, poses[k])[output]);
  }
  std::nth_element(errors.begin(), errors.begin() + errors.size() / 2, errors.end());
  return errors[errors.size() / 2];
}

}  // namespace nanotune::train
