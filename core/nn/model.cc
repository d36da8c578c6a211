#include "core/nn/model.h"

#include <cmath>
#include <random>
#include <stdexcept>
#include <string>
#include <utility>

namespace nanotune::nn {
namespace {

// Uniform in [lo, hi) from the top 53 bits of one mt19937_64 draw. Written out here
// rather than using std::uniform_real_distribution, whose algorithm the standard
// leaves to the library, so the same seed gives the same bits everywhere.
float UniformSample(std::mt19937_64& generator, double lo, double hi) {
  const double unit = static_cast<double>(generator() >> 11) * 0x1.0p-53;
  return static_cast<float>(lo + (hi - lo) * unit);
}

void FillUniform(Tensor& tensor, double bound, std::mt19937_64& generator) {
  for (int64_t i = 0; i < tensor.size(); ++i) tensor[i] = UniformSample(generator, -bound, bound);
}

// The tensors a layer must hold: shapes as documented in model.h; an empty shape
// (count 0) means "no such tensor".
struct ExpectedShapes {
  Shape weight, bias, running_mean, running_var;
};

ExpectedShapes ShapesFor(const LayerSpec& layer) {
  ExpectedShapes s;
  switch (layer.kind) {
    case LayerKind::kConv2d:
      s.weight = {layer.output.c, layer.input.c, layer.kernel, layer.kernel};
      if (layer.has_bias) s.bias = {layer.output.c, 1, 1, 1};
      break;
    case LayerKind::kBatchNorm2d:
      s.weight = s.bias = s.running_mean = s.running_var = {layer.input.c, 1, 1, 1};
      break;
    case LayerKind::kLinear:
      s.weight = {layer.output.c, static_cast<int>(layer.input.count()), 1, 1};
      if (layer.has_bias) s.bias = {layer.output.c, 1, 1, 1};
      break;
    default:
      break;
  }
  return s;
}

void CheckTensor(const LayerSpec& layer, const char* what, const Tensor& tensor, const Shape& want) {
  const bool want_empty = want.count() == 0;
  if (want_empty ? tensor.empty() : (tensor.shape() == want && tensor.size() == want.count())) return;
  throw std::invalid_argument(
      std::string(ToString(layer.kind)) + " layer '" + layer.name + "': " + what + " has shape " +
      (tensor.empty() ? std::string("(empty)") : tensor.shape().ToString()) + ", expected " +
      (want_empty ? std::string("(empty)") : want.ToString()));
}

}  // namespace

Model InitModel(const ModelSpec& spec, uint64_t seed) {
  std::mt19937_64 generator(seed);
  Model model{.spec = spec, .layers = std::vector<LayerParameters>(spec.layers.size())};
  for (size_t i = 0; i < spec.layers.size(); ++i) {
    const LayerSpec& layer = spec.layers[i];
    const ExpectedShapes shapes = ShapesFor(layer);
    LayerParameters& p = model.layers[i];
    if (layer.kind == LayerKind::kConv2d || layer.kind == LayerKind::kLinear) {
      // kaiming_uniform_(a = sqrt(5)): gain sqrt(2 / (1 + 5)), bound gain * sqrt(3 / fan_in)
      // = 1 / sqrt(fan_in); PyTorch's bias bound is 1 / sqrt(fan_in) as well.
      const int64_t fan_in = shapes.weight.per_sample();
      const double bound = 1.0 / std::sqrt(static_cast<double>(fan_in));
      p.weight = Tensor(shapes.weight);
      FillUniform(p.weight, bound, generator);
      if (layer.has_bias) {
        p.bias = Tensor(shapes.bias);
        FillUniform(p.bias, bound, generator);
      }
    } else if (layer.kind == LayerKind::kBatchNorm2d) {
      p.weight = Tensor(shapes.weight, 1.0f);
      p.bias = Tensor(shapes.bias, 0.0f);
      p.running_mean = Tensor(shapes.running_mean, 0.0f);
      p.running_var = Tensor(shapes.running_var, 1.0f);
    }
  }
  return model;
}

void CheckModelShapes(const Model& model) {
  if (model.layers.size() != model.spec.layers.size()) {
    throw std::invalid_argument("model has " + std::to_string(model.layers.size()) +
                                " parameter entries for " + std::to_string(model.spec.layers.size()) +
                                " layers");
  }
  for (size_t i = 0; i < model.spec.layers.size(); ++i) {
    const LayerSpec& layer = model.spec.layers[i];
    const ExpectedShapes want = ShapesFor(layer);
    const LayerParameters& p = model.layers[i];
    CheckTensor(layer, "weight", p.weight, want.weight);
    CheckTensor(layer, "bias", p.bias, want.bias);
    CheckTensor(layer, "running_mean", p.running_mean, want.running_mean);
    CheckTensor(layer, "running_var", p.running_var, want.running_var);
  }
}

Model BlendModels(const Model& from, const Model& to, double t) {
  if (!std::isfinite(t)) throw std::invalid_argument("BlendModels: t must be finite, got " + std::to_string(t));
  if (from.layers.size() != to.layers.size() || from.spec.layers.size() != to.spec.layers.size()) {
    throw std::invalid_argument("BlendModels: models of " + std::to_string(from.layers.size()) + " and " +
                                std::to_string(to.layers.size()) + " layers");
  }
  Model out = from;
  for (size_t i = 0; i < out.layers.size(); ++i) {
    LayerParameters& o = out.layers[i];
    const LayerParameters& b = to.layers[i];
    for (auto [mine, theirs] : {std::pair{&o.weight, &b.weight}, std::pair{&o.bias, &b.bias},
                                std::pair{&o.running_mean, &b.running_mean}, std::pair{&o.running_var, &b.running_var}}) {
      if (mine->shape() != theirs->shape()) {
        throw std::invalid_argument("BlendModels: layer " + std::to_string(i) + " tensors " + mine->shape().ToString() +
                                    " and " + theirs->shape().ToString() + " differ");
      }
      for (int64_t k = 0; k < mine->size(); ++k) {
        const double a = (*mine)[k];
        (*mine)[k] = static_cast<float>(a + t * (static_cast<double>((*theirs)[k]) - a));
      }
    }
  }
  return out;
}

bool AllParametersFinite(const Model& model) {
  for (const LayerParameters& layer : model.layers) {
    for (const Tensor* t : {&layer.weight, &layer.bias, &layer.running_mean, &layer.running_var}) {
      for (int64_t k = 0; k < t->size(); ++k) {
        if (!std::isfinite((*t)[k])) return false;
      }
    }
  }
  return true;
}

}  // namespace nanotune::nn
