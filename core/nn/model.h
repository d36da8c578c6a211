#pragma once
// A model: its description plus the values of its parameters and buffers. This is
// what ONNX files hold and what the float and integer trainers start from.

#include <cstdint>
#include <vector>

#include "core/nn/model_spec.h"
#include "core/nn/tensor.h"

namespace nanotune::nn {

// Parameters of one layer; tensors are empty where the layer has no such parameter.
//   Conv2d:      weight [out, in, k, k], bias [out, 1, 1, 1] (optional)
//   BatchNorm2d: weight (gamma) and bias (beta) [c, 1, 1, 1]; running_mean and
//                running_var [c, 1, 1, 1] are buffers, not trained by gradients
//   Linear:      weight [out, in, 1, 1] (row-major out x in, as PyTorch), bias [out, 1, 1, 1]
struct LayerParameters {
  Tensor weight;
  Tensor bias;
  Tensor running_mean;
  Tensor running_var;
};

struct Model {
  ModelSpec spec;
  std::vector<LayerParameters> layers;  // one entry per spec.layers entry
};

// A model with PyTorch's default initialisation (Kaiming-uniform weights with
// a = sqrt(5), uniform biases in +-1/sqrt(fan_in), BN gamma 1, beta 0, running
// mean 0, running var 1), drawn from `seed`.
Model InitModel(const ModelSpec& spec, uint64_t seed);

// Throws std::invalid_argument naming the first layer whose tensors do not have the
// shapes the spec implies.
void CheckModelShapes(const Model& model);

// from + t (to - from) for every weight, bias and batch-norm statistic: a point on the
// straight line between two models of one network in weight space (t = 0 is `from`,
// t = 1 is `to`). Throws std::invalid_argument when their specs' layers or tensor shapes
// differ, or t is not finite.
Model BlendModels(const Model& from, const Model& to, double t);

// Whether every weight, bias and batch-norm statistic is finite.
bool AllParametersFinite(const Model& model);

}  // namespace nanotune::nn
