#include "core/nn/model_spec.h"

#include <stdexcept>

namespace nanotune::nn {

std::string_view ToString(LayerKind kind) {
  switch (kind) {
    case LayerKind::kConv2d: return "Conv2d";
    case LayerKind::kBatchNorm2d: return "BatchNorm2d";
    case LayerKind::kReLU: return "ReLU";
    case LayerKind::kMaxPool2d: return "MaxPool2d";
    case LayerKind::kDropout: return "Dropout";
    case LayerKind::kFlatten: return "Flatten";
    case LayerKind::kLinear: return "Linear";
  }
  return "?";
}

std::string FeatureShape::ToString() const {
  return std::to_string(c) + "x" + std::to_string(h) + "x" + std::to_string(w);
}

int64_t LayerSpec::WeightCount() const {
  switch (kind) {
    case LayerKind::kConv2d: return int64_t{output.c} * input.c * kernel * kernel;
    case LayerKind::kBatchNorm2d: return input.c;
    case LayerKind::kLinear: return input.count() * output.c;
    default: return 0;
  }
}

int64_t LayerSpec::BiasCount() const {
  switch (kind) {
    case LayerKind::kConv2d:
    case LayerKind::kLinear: return has_bias ? output.c : 0;
    case LayerKind::kBatchNorm2d: return input.c;
    default: return 0;
  }
}

int64_t LayerSpec::ForwardMacs() const {
  switch (kind) {
    case LayerKind::kConv2d: return output.count() * input.c * kernel * kernel;
    case LayerKind::kLinear: return input.count() * output.c;
    default: return 0;
  }
}

int64_t ModelSpec::ParameterCount() const {
  int64_t total = 0;
  for (const auto& layer : layers) total += layer.ParameterCount();
  return total;
}

int64_t ModelSpec::ForwardMacs() const {
  int64_t total = 0;
  for (const auto& layer : layers) total += layer.ForwardMacs();
  return total;
}

int ModelSpec::LastLinearIndex() const {
  for (int i = static_cast<int>(layers.size()) - 1; i >= 0; --i) {
    if (layers[i].kind == LayerKind::kLinear) return i;
  }
  return -1;
}

int ModelSpec::IndexOf(std::string_view layer_name) const {
  for (int i = 0; i < static_cast<int>(layers.size()); ++i) {
    if (layers[i].name == layer_name) return i;
  }
  return -1;
}

ModelSpecBuilder::ModelSpecBuilder(std::string name, FeatureShape input) {
  if (input.count() <= 0) throw std::invalid_argument("model input shape " + input.ToString() + " is empty");
  spec_.name = std::move(name);
  spec_.input = input;
}

ModelSpecBuilder& ModelSpecBuilder::Conv2d(std::string name, int out_channels, int kernel,
                                           int stride, int padding, bool bias) {
  const FeatureShape in = current();
  if (out_channels <= 0 || kernel <= 0 || stride <= 0 || padding < 0) {
    throw std::invalid_argument("conv " + name + ": invalid channels/kernel/stride/padding");
  }
  LayerSpec layer{.kind = LayerKind::kConv2d, .name = std::move(name), .input = in,
                  .output = {out_channels, ConvOutputSize(in.h, kernel, stride, padding),
                             ConvOutputSize(in.w, kernel, stride, padding)},
                  .kernel = kernel, .stride = stride, .padding = padding, .has_bias = bias};
  if (layer.output.h <= 0 || layer.output.w <= 0) {
    throw std::invalid_argument("conv " + layer.name + ": kernel larger than input " + in.ToString());
  }
  spec_.layers.push_back(std::move(layer));
  return *this;
}

ModelSpecBuilder& ModelSpecBuilder::BatchNorm2d(std::string name) {
  spec_.layers.push_back({.kind = LayerKind::kBatchNorm2d, .name = std::move(name),
                          .input = current(), .output = current()});
  return *this;
}

ModelSpecBuilder& ModelSpecBuilder::ReLU(std::string name) {
  spec_.layers.push_back({.kind = LayerKind::kReLU, .name = std::move(name), .input = current(),
                          .output = current()});
  return *this;
}

ModelSpecBuilder& ModelSpecBuilder::MaxPool2d(std::string name, int kernel, int stride) {
  const FeatureShape in = current();
  if (kernel <= 0 || stride <= 0 || kernel > in.h || kernel > in.w) {
    throw std::invalid_argument("maxpool " + name + ": invalid kernel/stride for input " + in.ToString());
  }
  spec_.layers.push_back({.kind = LayerKind::kMaxPool2d, .name = std::move(name), .input = in,
                          .output = {in.c, ConvOutputSize(in.h, kernel, stride, 0),
                                     ConvOutputSize(in.w, kernel, stride, 0)},
                          .kernel = kernel, .stride = stride});
  return *this;
}

ModelSpecBuilder& ModelSpecBuilder::Dropout(std::string name, float p) {
  if (!(p >= 0.0f && p < 1.0f)) throw std::invalid_argument("dropout " + name + ": p must be in [0, 1)");
  spec_.layers.push_back({.kind = LayerKind::kDropout, .name = std::move(name), .input = current(),
                          .output = current(), .dropout_p = p});
  return *this;
}

ModelSpecBuilder& ModelSpecBuilder::Flatten(std::string name) {
  const FeatureShape in = current();
  spec_.layers.push_back({.kind = LayerKind::kFlatten, .name = std::move(name), .input = in,
                          .output = {static_cast<int>(in.count()), 1, 1}});
  return *this;
}

ModelSpecBuilder& ModelSpecBuilder::Linear(std::string name, int out_features, bool bias) {
  const FeatureShape in = current();
  if (in.h != 1 || in.w != 1) {
    throw std::invalid_argument("linear " + name + ": input " + in.ToString() + " is not flat");
  }
  if (out_features <= 0) throw std::invalid_argument("linear " + name + ": out_features must be > 0");
  spec_.layers.push_back({.kind = LayerKind::kLinear, .name = std::move(name), .input = in,
                          .output = {out_features, 1, 1}, .has_bias = bias});
  return *this;
}

ModelSpec FrontnetSpec() {
  ModelSpecBuilder b("frontnet160x32", {1, 96, 160});
  // Stem: features.0..3. Then three residual-free blocks of two convs, as in PyTorch's
  // Sequential: every conv is bias-free and followed by BatchNorm and ReLU.
  b.Conv2d("features.0", 32, 5, 2, 2, false).BatchNorm2d("features.1").ReLU("features.2");
  b.MaxPool2d("features.3", 2, 2);
  const int channels[3] = {32, 64, 128};
  int index = 4;
  for (int block = 0; block < 3; ++block) {
    for (int conv = 0; conv < 2; ++conv) {
      const int stride = conv == 0 ? 2 : 1;
      b.Conv2d("features." + std::to_string(index), channels[block], 3, stride, 1, false);
      b.BatchNorm2d("features." + std::to_string(index + 1));
      b.ReLU("features." + std::to_string(index + 2));
      index += 3;
    }
  }
  b.Flatten("flatten").Dropout("dropout", 0.5f).Linear("fc", 4, true);
  return b.Build();
}

}  // namespace nanotune::nn
