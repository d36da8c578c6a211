#include "core/train/optimizer.h"

#include <algorithm>
#include <cmath>

namespace nanotune::train {

void Adam::Step(const std::vector<nn::TrainedParameter>& parameters) {
  for (const auto& p : parameters) {
    Moments& s = state_[p.name];
    if (s.m.size() != p.value->size()) {
      s.m = nn::Tensor(p.value->shape());
      s.v = nn::Tensor(p.value->shape());
      s.step = 0;
    }
    ++s.step;
    // The arithmetic of torch.optim.Adam's single-tensor path, in float like PyTorch.
    // PyTorch passes 1 - beta as a Python (double) scalar that the kernel rounds to
    // float: 0.1f and 0.001f, not 1.0f - 0.9f = 0.100000024f and 1.0f - 0.999f =
    // 0.00099998713f, which would bias every step.
    const float beta2 = static_cast<float>(options_.beta2);
    const float one_minus_beta1 = static_cast<float>(1.0 - options_.beta1);
    const float one_minus_beta2 = static_cast<float>(1.0 - options_.beta2);
    const double bias_correction1 = 1.0 - std::pow(options_.beta1, static_cast<double>(s.step));
    const double bias_correction2 = 1.0 - std::pow(options_.beta2, static_cast<double>(s.step));
    const float step_size = static_cast<float>(options_.lr / bias_correction1);
    const float bias_correction2_sqrt = static_cast<float>(std::sqrt(bias_correction2));
    const float eps = static_cast<float>(options_.eps);
    float* value = p.value->data();
    const float* grad = p.grad->data();
    float* m = s.m.data();
    float* v = s.v.data();
    const int64_t size = p.value->size();
    // (A parallel region costs more than the update of a small tensor.)
    const int threads = size >= (int64_t{1} << 14) ? std::max(1, options_.threads) : 1;
#pragma omp parallel for schedule(static) num_threads(threads) if (threads > 1)
    for (int64_t i = 0; i < size; ++i) {
      const float g = grad[i];
      m[i] += one_minus_beta1 * (g - m[i]);  // exp_avg.lerp_(grad, 1 - beta1)
      v[i] = v[i] * beta2 + one_minus_beta2 * g * g;  // mul_(beta2).addcmul_(g, g, 1 - beta2)
      const float denom = std::sqrt(v[i]) / bias_correction2_sqrt + eps;
      value[i] -= step_size * (m[i] / denom);
    }
  }
}

int64_t Adam::state_bytes() const {
  int64_t bytes = 0;
  for (const auto& [name, s] : state_) bytes += (s.m.size() + s.v.size()) * sizeof(float);
  return bytes;
}

void Sgd::Step(const std::vector<nn::TrainedParameter>& parameters) {
  const float lr = static_cast<float>(options_.lr);
  const float momentum = static_cast<float>(options_.momentum);
  for (const auto& p : parameters) {
    float* value = p.value->data();
    const float* grad = p.grad->data();
    if (momentum == 0.0f) {
      for (int64_t i = 0; i < p.value->size(); ++i) value[i] -= lr * grad[i];
      continue;
    }
    nn::Tensor& velocity = velocity_[p.name];
    const bool first = velocity.size() != p.value->size();
    if (first) velocity = nn::Tensor(p.value->shape());
    float* b = velocity.data();
    for (int64_t i = 0; i < p.value->size(); ++i) {
      b[i] = first ? grad[i] : momentum * b[i] + grad[i];  // torch: buf = grad at the first step
      value[i] -= lr * b[i];
    }
  }
}

int64_t Sgd::state_bytes() const {
  int64_t bytes = 0;
  for (const auto& [name, v] : velocity_) bytes += v.size() * sizeof(float);
  return bytes;
}

}  // namespace nanotune::train
