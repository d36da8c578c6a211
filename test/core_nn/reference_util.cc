#include "test/core_nn/reference_util.h"

#include <cmath>
#include <limits>
#include <stdexcept>

namespace nanotune::test_ref {

using nn::LayerKind;

std::vector<DLayer> ToDouble(const nn::Model& model) {
  std::vector<DLayer> out(model.layers.size());
  auto copy = [](const nn::Tensor& t) { return std::vector<double>(t.data(), t.data() + t.size()); };
  for (size_t i = 0; i < model.layers.size(); ++i) {
    out[i] = {copy(model.layers[i].weight), copy(model.layers[i].bias),
              copy(model.layers[i].running_mean), copy(model.layers[i].running_var)};
  }
  return out;
}

DTensor LayerForward(const nn::LayerSpec& spec, const DLayer& p, const DTensor& x, bool batch_stats,
                     const std::vector<bool>* dropout_keep) {
  const nn::FeatureShape o = spec.output;
  DTensor y(x.n, o.c, o.h, o.w);
  switch (spec.kind) {
    case LayerKind::kConv2d: {
      const int k = spec.kernel;
      for (int n = 0; n < x.n; ++n)
        for (int co = 0; co < o.c; ++co)
          for (int oh = 0; oh < o.h; ++oh)
            for (int ow = 0; ow < o.w; ++ow) {
              double sum = spec.has_bias ? p.bias[co] : 0.0;
              for (int ci = 0; ci < x.c; ++ci)
                for (int kh = 0; kh < k; ++kh)
                  for (int kw = 0; kw < k; ++kw) {
                    const int ih = oh * spec.stride - spec.padding + kh;
                    const int iw = ow * spec.stride - spec.padding + kw;
                    if (ih < 0 || iw < 0 || ih >= x.h || iw >= x.w) continue;
                    sum += p.weight[((int64_t{co} * x.c + ci) * k + kh) * k + kw] * x.at(n, ci, ih, iw);
                  }
              y.at(n, co, oh, ow) = sum;
            }
      return y;
    }
    case LayerKind::kBatchNorm2d: {
      const double count = double(x.n) * x.h * x.w;
      for (int c = 0; c < x.c; ++c) {
        double mean = p.running_mean[c], var = p.running_var[c];
        if (batch_stats) {
          double s = 0, sq = 0;
          for (int n = 0; n < x.n; ++n)
            for (int a = 0; a < x.h; ++a)
              for (int b = 0; b < x.w; ++b) s += x.at(n, c, a, b);
          mean = s / count;
          for (int n = 0; n < x.n; ++n)
            for (int a = 0; a < x.h; ++a)
              for (int b = 0; b < x.w; ++b) sq += (x.at(n, c, a, b) - mean) * (x.at(n, c, a, b) - mean);
          var = sq / count;
        }
        for (int n = 0; n < x.n; ++n)
          for (int a = 0; a < x.h; ++a)
            for (int b = 0; b < x.w; ++b)
              y.at(n, c, a, b) = (x.at(n, c, a, b) - mean) / std::sqrt(var + 1e-5) * p.weight[c] + p.bias[c];
      }
      return y;
    }
    case LayerKind::kReLU:
      for (size_t i = 0; i < x.v.size(); ++i) y.v[i] = std::max(0.0, x.v[i]);
      return y;
    case LayerKind::kMaxPool2d: {
      const int k = spec.kernel;
      for (int n = 0; n < x.n; ++n)
        for (int c = 0; c < x.c; ++c)
          for (int oh = 0; oh < o.h; ++oh)
            for (int ow = 0; ow < o.w; ++ow) {
              double best = -std::numeric_limits<double>::infinity();
              for (int kh = 0; kh < k; ++kh)
                for (int kw = 0; kw < k; ++kw)
                  best = std::max(best, x.at(n, c, oh * spec.stride + kh, ow * spec.stride + kw));
              y.at(n, c, oh, ow) = best;
            }
      return y;
    }
    case LayerKind::kDropout:
      for (size_t i = 0; i < x.v.size(); ++i) {
        const bool keep = dropout_keep == nullptr || (*dropout_keep)[i];
        y.v[i] = dropout_keep == nullptr ? x.v[i] : (keep ? x.v[i] / (1.0 - spec.dropout_p) : 0.0);
      }
      return y;
    case LayerKind::kFlatten:
      y.v = x.v;  // NCHW order is already PyTorch's flatten order
      return y;
    case LayerKind::kLinear: {
      const int in = static_cast<int>(spec.input.count());
      for (int n = 0; n < x.n; ++n)
        for (int j = 0; j < o.c; ++j) {
          double sum = spec.has_bias ? p.bias[j] : 0.0;
          for (int i = 0; i < in; ++i) sum += p.weight[int64_t{j} * in + i] * x.v[int64_t{n} * in + i];
          y.v[int64_t{n} * o.c + j] = sum;
        }
      return y;
    }
  }
  throw std::logic_error("unknown layer kind");
}

DTensor NetworkForward(const nn::ModelSpec& spec, const std::vector<DLayer>& params, const DTensor& x,
                       bool batch_stats) {
  DTensor current = x;
  for (size_t i = 0; i < spec.layers.size(); ++i) {
    current = LayerForward(spec.layers[i], params[i], current, batch_stats);
  }
  return current;
}

double Dot(const DTensor& y, const std::vector<double>& r) {
  double sum = 0.0;
  for (size_t i = 0; i < y.v.size(); ++i) sum += y.v[i] * r[i];
  return sum;
}

double CentralDifference(double* value, double h, const std::function<double()>& f) {
  const double saved = *value;
  *value = saved + h;
  const double plus = f();
  *value = saved - h;
  const double minus = f();
  *value = saved;
  return (plus - minus) / (2.0 * h);
}

}  // namespace nanotune::test_ref
