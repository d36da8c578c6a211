#include "core/nn/internal/linear.h"

#include <cassert>

#include <Eigen/Core>

namespace nanotune::nn {
namespace {
using RowMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using RowMap = Eigen::Map<RowMatrix>;
using ConstRowMap = Eigen::Map<const RowMatrix>;
}  // namespace

Linear::Linear(const LayerSpec& spec, LayerParameters* params) : Layer(spec, params) {
  assert(spec.kind == LayerKind::kLinear && params != nullptr);
}

void Linear::Forward(const BatchActivation& x, BatchActivation* y, const LayerContext&) {
  const int batch = x.batch();
  const int in = static_cast<int>(spec_.input.count());
  const int out = spec_.output.c;
  y->Resize(batch, spec_.output);
  RowMap result(y->data(), out, batch);
  result.noalias() = ConstRowMap(params_->weight.data(), out, in) * ConstRowMap(x.data(), in, batch);
  if (spec_.has_bias) {
    for (int o = 0; o < out; ++o) result.row(o).array() += params_->bias[o];
  }
}

void Linear::Backward(const BatchActivation& x, const BatchActivation& dy, BatchActivation* dx,
                      const LayerContext&) {
  const int batch = dy.batch();
  const int in = static_cast<int>(spec_.input.count());
  const int out = spec_.output.c;
  ConstRowMap g(dy.data(), out, batch);
  if (needs_.weight_grad) {
    weight_grad_.Resize(params_->weight.shape());
    RowMap(weight_grad_.data(), out, in).noalias() = g * ConstRowMap(x.data(), in, batch).transpose();
  }
  if (needs_.bias_grad && spec_.has_bias) {
    bias_grad_.Resize(params_->bias.shape());
    for (int o = 0; o < out; ++o) bias_grad_[o] = g.row(o).sum();
  }
  if (needs_.input_grad && dx != nullptr) {
    dx->Resize(batch, spec_.input);
    RowMap(dx->data(), in, batch).noalias() =
        ConstRowMap(params_->weight.data(), out, in).transpose() * g;
  }
}

}  // namespace nanotune::nn
