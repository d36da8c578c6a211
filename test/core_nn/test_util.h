#pragma once
// Conversions and random data shared by the core/nn tests.

#include <gtest/gtest.h>

#include <random>
#include <string>
#include <vector>

#include "core/nn/internal/activation.h"
#include "core/nn/internal/kernel_table.h"
#include "core/nn/model.h"
#include "test/core_nn/reference_util.h"

namespace nanotune::test_ref {

inline std::vector<double> RandomVector(int64_t size, uint64_t seed, double lo = -1.0, double hi = 1.0) {
  std::mt19937_64 rng(seed);
  std::vector<double> v(size);
  for (auto& x : v) x = lo + (hi - lo) * (static_cast<double>(rng() >> 11) * 0x1.0p-53);
  return v;
}

// Float NCHW tensor with values exactly representable in both precisions.
inline nn::Tensor RandomTensor(nn::Shape shape, uint64_t seed) {
  nn::Tensor t(shape);
  const auto v = RandomVector(t.size(), seed);
  for (int64_t i = 0; i < t.size(); ++i) t[i] = static_cast<float>(v[i]);
  return t;
}

inline DTensor ToDTensor(const nn::Tensor& t) {
  DTensor d(t.shape().n, t.shape().c, t.shape().h, t.shape().w);
  for (int64_t i = 0; i < t.size(); ++i) d.v[i] = t[i];
  return d;
}

inline nn::Tensor ToFloatTensor(const std::vector<double>& v, nn::Shape shape) {
  nn::Tensor t(shape);
  for (int64_t i = 0; i < t.size(); ++i) t[i] = static_cast<float>(v[i]);
  return t;
}

// A model with PyTorch initialisation and batch-norm parameters and statistics
// moved away from the identity, so that every term of the gradient matters.
inline nn::Model RandomModel(const nn::ModelSpec& spec, uint64_t seed) {
  nn::Model model = nn::InitModel(spec, seed);
  std::mt19937_64 rng(seed + 100);
  auto uniform = [&](double lo, double hi) {
    return static_cast<float>(lo + (hi - lo) * (static_cast<double>(rng() >> 11) * 0x1.0p-53));
  };
  for (auto& layer : model.layers) {
    if (layer.running_var.empty()) continue;
    for (int64_t i = 0; i < layer.weight.size(); ++i) {
      layer.weight[i] = uniform(0.5, 1.5);
      layer.bias[i] = uniform(-0.3, 0.3);
      layer.running_mean[i] = uniform(-0.2, 0.2);
      layer.running_var[i] = uniform(0.5, 2.0);
    }
  }
  return model;
}

// The CPU levels this machine runs, best first: tests run every kernel at each.
inline std::vector<Isa> AvailableIsas() {
  std::vector<Isa> levels;
  for (Isa isa : {Isa::kAvx512, Isa::kAvx2, Isa::kPortable}) {
    if (nn::KernelsFor(isa) != nullptr) levels.push_back(isa);
  }
  return levels;
}

// Runs the kernels of `isa` while in scope, then those in use before.
class ScopedIsa {
 public:
  explicit ScopedIsa(Isa isa) : before_(nn::Kernels().isa) { nn::SetKernelsForTesting(isa); }
  ~ScopedIsa() { nn::SetKernelsForTesting(before_); }
  ScopedIsa(const ScopedIsa&) = delete;
  ScopedIsa& operator=(const ScopedIsa&) = delete;

 private:
  Isa before_;
};

// Runs fn() at every CPU level this machine has; stops at the first fatal failure.
template <typename Fn>
void ForEachIsa(const Fn& fn) {
  for (Isa isa : AvailableIsas()) {
    SCOPED_TRACE(std::string("NANOTUNE_ISA level ") + std::string(IsaName(isa)));
    ScopedIsa level(isa);
    fn();
    if (::testing::Test::HasFatalFailure()) return;
  }
}

// Tolerance for a float analytic gradient against a double finite difference.
inline double GradientTolerance(double expected) { return 2e-3 * std::max(1.0, std::abs(expected)) + 1e-4; }

}  // namespace nanotune::test_ref
