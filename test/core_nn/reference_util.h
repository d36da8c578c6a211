#pragma once
// A plain double-precision implementation of the layers, written for clarity, not
// speed: the oracle for the float kernels' forward values and (through central
// finite differences) their gradients. Tensors are NCHW.

#include <cstdint>
#include <functional>
#include <vector>

#include "core/nn/model.h"

namespace nanotune::test_ref {

struct DTensor {
  int n = 0, c = 0, h = 1, w = 1;
  std::vector<double> v;
  DTensor() = default;
  DTensor(int n_, int c_, int h_, int w_) : n(n_), c(c_), h(h_), w(w_), v(int64_t{n_} * c_ * h_ * w_, 0.0) {}
  double& at(int a, int b, int y, int x) { return v[((int64_t{a} * c + b) * h + y) * w + x]; }
  double at(int a, int b, int y, int x) const { return v[((int64_t{a} * c + b) * h + y) * w + x]; }
};

// Layer parameters in double.
struct DLayer {
  std::vector<double> weight, bias, running_mean, running_var;
};
std::vector<DLayer> ToDouble(const nn::Model& model);

// One layer forward. `batch_stats`: BN normalises by batch statistics (biased
// variance) instead of the running ones. `dropout_keep` (may be null) gives, per
// element of the dropout input, whether it is kept (scaled by 1/(1-p)).
DTensor LayerForward(const nn::LayerSpec& spec, const DLayer& p, const DTensor& x, bool batch_stats,
                     const std::vector<bool>* dropout_keep = nullptr);

// The whole network; returns [N, out] as a DTensor with c = out.
DTensor NetworkForward(const nn::ModelSpec& spec, const std::vector<DLayer>& params, const DTensor& x,
                       bool batch_stats);

// sum_i r_i * y_i: the scalar whose gradient the tests check (dL/dy = r).
double Dot(const DTensor& y, const std::vector<double>& r);

// Central difference of f at *value with step h, restoring *value.
double CentralDifference(double* value, double h, const std::function<double()>& f);

}  // namespace nanotune::test_ref
