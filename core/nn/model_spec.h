#pragma once
// The description of a network: layer kinds, hyper-parameters and shapes, with no
// kernels attached. The float trainer (core/nn), the integer GAP8 trainer (quant/)
// and the cost model (gapmodel/) all work from this description.

#include <cstdint>
#include <string>
#include <string_view>
#include <vector>

namespace nanotune::nn {

// BatchNorm's epsilon: PyTorch's default, the one PULP-Frontnet was trained with.
inline constexpr float kBatchNormEps = 1e-5f;

enum class LayerKind { kConv2d, kBatchNorm2d, kReLU, kMaxPool2d, kDropout, kFlatten, kLinear };

std::string_view ToString(LayerKind kind);

// Output rows (or columns) of a conv or pool window over `in` of them: floor division,
// as PyTorch (a pool is a conv with no padding).
inline int ConvOutputSize(int in, int kernel, int stride, int padding) {
  return (in + 2 * padding - kernel) / stride + 1;
}

// Per-sample feature shape (channels x height x width); a vector is c x 1 x 1.
struct FeatureShape {
  int c = 0;
  int h = 1;
  int w = 1;

  int64_t count() const { return int64_t{c} * h * w; }
  bool operator==(const FeatureShape&) const = default;
  std::string ToString() const;  // "32x48x80"
};

struct LayerSpec {
  LayerKind kind = LayerKind::kReLU;
  std::string name;  // the PyTorch/ONNX module name, e.g. "features.0" or "fc"
  FeatureShape input;
  FeatureShape output;
  int kernel = 0;  // conv and max-pool: square kernel size
  int stride = 1;
  int padding = 0;
  bool has_bias = false;   // conv and linear
  float dropout_p = 0.0f;  // dropout

  // Parameter counts. BatchNorm: weight = gamma, bias = beta (running statistics
  // are buffers, not parameters). Layers without parameters return 0.
  int64_t WeightCount() const;
  int64_t BiasCount() const;
  int64_t ParameterCount() const { return WeightCount() + BiasCount(); }
  // Multiply-accumulates of the forward pass for one sample: conv and linear only.
  int64_t ForwardMacs() const;
  bool HasParameters() const { return ParameterCount() > 0; }
};

struct ModelSpec {
  std::string name;
  FeatureShape input;
  std::vector<LayerSpec> layers;

  FeatureShape output() const { return layers.empty() ? input : layers.back().output; }
  int64_t ParameterCount() const;
  int64_t ForwardMacs() const;
  // Index of the last Linear layer (the "fc" of the fine-tuning methods), or -1.
  int LastLinearIndex() const;
  // Index of the layer with this name, or -1.
  int IndexOf(std::string_view layer_name) const;
};

// Builds a ModelSpec layer by layer, computing each output shape from the previous
// one. Throws std::invalid_argument when a layer does not fit its input.
class ModelSpecBuilder {
 public:
  ModelSpecBuilder(std::string name, FeatureShape input);

  ModelSpecBuilder& Conv2d(std::string name, int out_channels, int kernel, int stride, int padding,
                           bool bias);
  ModelSpecBuilder& BatchNorm2d(std::string name);
  ModelSpecBuilder& ReLU(std::string name);
  ModelSpecBuilder& MaxPool2d(std::string name, int kernel, int stride);
  ModelSpecBuilder& Dropout(std::string name, float p);
  ModelSpecBuilder& Flatten(std::string name);
  ModelSpecBuilder& Linear(std::string name, int out_features, bool bias);

  ModelSpec Build() const { return spec_; }

 private:
  FeatureShape current() const { return spec_.output(); }
  ModelSpec spec_;
};

// PULP-Frontnet 160x32 (idsia-robotics/pulp-frontnet), input 1x96x160, output
// (x, y, z, phi). Layer names match the PyTorch state dict and the ONNX initializers.
ModelSpec FrontnetSpec();

}  // namespace nanotune::nn
