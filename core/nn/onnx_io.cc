#include "core/nn/onnx_io.h"

#include <algorithm>
#include <cctype>
#include <cmath>
#include <cstdio>
#include <cstring>
#include <filesystem>
#include <fstream>
#include <map>
#include <stdexcept>
#include <string>
#include <string_view>
#include <vector>

#include <onnx/checker.h>
#include <onnx/onnx_pb.h>

#include "core/util/atomic_file.h"

namespace nanotune::nn {
namespace {

// PyTorch writes BatchNormalization with these; nanotune's BatchNorm2d uses the same
// epsilon and PyTorch's momentum 0.1 (ONNX's momentum is 1 - PyTorch's).
constexpr float kOnnxBatchNormMomentum = 0.9f;
// PULP-Frontnet's dropout before the last Linear; eval-mode exports drop the node.
constexpr float kFrontnetDropout = 0.5f;
constexpr int kOpsetVersion = 13;
constexpr int kIrVersion = 7;
// Largest |value| an imported parameter may have. Frontnet's largest (a running
// variance of the first batch norm, on 0..255 pixels) is far below; 1e8 leaves room
// for any real network while refusing values whose products overflow float.
constexpr float kMaxAbsParameter = 1e8f;
constexpr const char* kInputName = "image";
constexpr const char* kOutputName = "pose";

std::string DimsToString(const std::vector<int64_t>& dims) {
  std::string s = "[";
  for (size_t i = 0; i < dims.size(); ++i) {
    s += i ? ", " : "";
    s += dims[i] < 0 ? "N" : std::to_string(dims[i]);  // -1: a symbolic (batch) dimension
  }
  return s + "]";
}

// ---------------------------------------------------------------------------------
// Import

std::string FormatFloat(float value) {
  char text[32];
  std::snprintf(text, sizeof(text), "%g", value);
  return text;
}

std::string Describe(const onnx::NodeProto& node) {
  return node.op_type() + " node '" + node.name() + "'";
}

const onnx::AttributeProto* FindAttribute(const onnx::NodeProto& node, std::string_view name) {
  for (const auto& attribute : node.attribute()) {
    if (attribute.name() == name) return &attribute;
  }
  return nullptr;
}

int64_t IntAttribute(const onnx::NodeProto& node, std::string_view name, int64_t fallback) {
  const auto* attribute = FindAttribute(node, name);
  return attribute ? attribute->i() : fallback;
}

float FloatAttribute(const onnx::NodeProto& node, std::string_view name, float fallback) {
  const auto* attribute = FindAttribute(node, name);
  return attribute ? attribute->f() : fallback;
}

std::vector<int64_t> IntsAttribute(const onnx::NodeProto& node, std::string_view name,
                                   std::vector<int64_t> fallback) {
  const auto* attribute = FindAttribute(node, name);
  if (!attribute) return fallback;
  return {attribute->ints().begin(), attribute->ints().end()};
}

// All values of a per-axis attribute (strides, pads, kernel_shape) must agree, because
// nanotune's layers are square; returns that value.
int UniformValue(const onnx::NodeProto& node, std::string_view name, const std::vector<int64_t>& v) {
  if (v.empty()) throw std::runtime_error(Describe(node) + ": attribute " + std::string(name) + " is empty");
  for (int64_t x : v) {
    if (x != v[0]) {
      throw std::runtime_error(Describe(node) + ": unsupported " + std::string(name) + " " +
                               DimsToString(v) + " (only equal values on all axes are supported)");
    }
  }
  return static_cast<int>(v[0]);
}

void RequireAllOnes(const onnx::NodeProto& node, std::string_view name) {
  for (int64_t d : IntsAttribute(node, name, {})) {
    if (d != 1) {
      throw std::runtime_error(Describe(node) + ": unsupported " + std::string(name) + " " +
                               DimsToString(IntsAttribute(node, name, {})) + " (only 1 is supported)");
    }
  }
}

void RequireNoAutoPad(const onnx::NodeProto& node) {
  const auto* auto_pad = FindAttribute(node, "auto_pad");
  if (auto_pad && !auto_pad->s().empty() && auto_pad->s() != "NOTSET") {
    throw std::runtime_error(Describe(node) + ": unsupported auto_pad " + auto_pad->s());
  }
}

// "/features/features.2/Relu" -> "features.2"; "/Flatten" -> "flatten" (PyTorch's
// functional torch.flatten has no module of its own).
std::string ModuleName(const onnx::NodeProto& node, int node_index) {
  std::vector<std::string> parts;
  std::string part;
  for (char ch : node.name() + "/") {
    if (ch != '/') {
      part += ch;
    } else if (!part.empty()) {
      parts.push_back(std::move(part));
      part.clear();
    }
  }
  if (parts.size() >= 2) return parts[parts.size() - 2];
  if (parts.size() == 1 && parts[0] != node.op_type()) return parts[0];
  std::string lower;
  for (char ch : node.op_type()) lower += static_cast<char>(std::tolower(static_cast<unsigned char>(ch)));
  return parts.empty() ? lower + "_" + std::to_string(node_index) : lower;
}

// "features.0.weight" -> "features.0"; other initializer names fall back to the node's module.
std::string LayerName(const std::string& initializer, const onnx::NodeProto& node, int node_index) {
  constexpr std::string_view kSuffix = ".weight";
  if (initializer.size() > kSuffix.size() && initializer.ends_with(kSuffix)) {
    return initializer.substr(0, initializer.size() - kSuffix.size());
  }
  return ModuleName(node, node_index);
}

// Decodes an initializer's float values (raw little-endian bytes or float_data).
std::vector<float> FloatValues(const onnx::TensorProto& tensor) {
  if (tensor.data_type() != onnx::TensorProto::FLOAT) {
    throw std::runtime_error("initializer '" + tensor.name() + "' has data type " +
                             std::to_string(tensor.data_type()) + ", only float32 (1) is supported");
  }
  if (tensor.data_location() == onnx::TensorProto::EXTERNAL) {
    throw std::runtime_error("initializer '" + tensor.name() + "' stores its data externally (not supported)");
  }
  int64_t count = 1;
  for (int64_t d : tensor.dims()) count *= d;
  // Raw data is little-endian float32, the host's layout on the x86/ARM machines we target.
  const bool raw = !tensor.raw_data().empty();
  const int64_t stored = raw ? static_cast<int64_t>(tensor.raw_data().size() / sizeof(float))
                             : tensor.float_data_size();
  if (stored != count || (raw && tensor.raw_data().size() % sizeof(float) != 0)) {
    throw std::runtime_error("initializer '" + tensor.name() + "' holds " +
                             (raw ? std::to_string(tensor.raw_data().size()) + " bytes of raw_data"
                                  : std::to_string(stored) + " float_data values") +
                             " but its shape " + DimsToString({tensor.dims().begin(), tensor.dims().end()}) +
                             " needs " + std::to_string(count) + " floats (truncated or corrupt file?)");
  }
  std::vector<float> values(count);
  if (raw) {
    std::memcpy(values.data(), tensor.raw_data().data(), tensor.raw_data().size());
  } else {
    std::copy(tensor.float_data().begin(), tensor.float_data().end(), values.begin());
  }
  return values;
}

// Rejects what no trained network holds: a NaN or an infinity (which would make every
// prediction NaN) or a magnitude beyond kMaxAbsParameter (whose products overflow
// float). Names the initializer, the element and its user.
void CheckPlausible(const std::string& name, const std::vector<float>& values, const std::string& user) {
  for (size_t i = 0; i < values.size(); ++i) {
    if (!std::isfinite(values[i]) || std::abs(values[i]) > kMaxAbsParameter) {
      throw std::runtime_error("initializer '" + name + "' (of " + user + ") holds " + FormatFloat(values[i]) +
                               " at element " + std::to_string(i) +
                               (std::isfinite(values[i]) ? ", beyond the plausible magnitude " +
                                                               FormatFloat(kMaxAbsParameter)
                                                         : ", not a finite number") +
                               ": the model is corrupt or diverged in training");
    }
  }
}

// Walks a sequential ONNX graph and builds the spec and parameters layer by layer.
class Importer {
 public:
  Importer(const onnx::GraphProto& graph, const std::string& path)
      : graph_(graph), path_(path), builder_(ModelName(graph, path), ReadInput(graph)) {
    for (const auto& tensor : graph.initializer()) constants_[tensor.name()] = &tensor;
    current_ = input_name_;
  }

  Model Run() {
    const int last_linear = LastLinearNode();
    for (int i = 0; i < graph_.node_size(); ++i) {
      const onnx::NodeProto& node = graph_.node(i);
      if (node.op_type() == "Constant") {
        const auto* value = FindAttribute(node, "value");
        if (!value || node.output_size() != 1) {
          throw std::runtime_error(Describe(node) + ": only Constant nodes with a tensor value are supported");
        }
        constants_[node.output(0)] = &value->t();
        continue;
      }
      if (node.input_size() == 0 || node.input(0) != current_ || node.output_size() == 0) {
        throw std::runtime_error("'" + path_ + "' is not a sequential network: " + Describe(node) +
                                 " does not consume the previous output '" + current_ + "'");
      }
      if (i == last_linear) InsertFrontnetDropout();
      try {
        i = AddNode(i);
      } catch (const std::invalid_argument& e) {  // ModelSpecBuilder: the layer does not fit
        throw std::runtime_error(Describe(node) + " in '" + path_ + "': " + e.what());
      }
    }
    if (graph_.output_size() != 1 || graph_.output(0).name() != current_) {
      throw std::runtime_error("'" + path_ + "': the graph's output is not the last node's output '" +
                               current_ + "' (inconsistent graph)");
    }
    Model model{.spec = builder_.Build(), .layers = std::move(parameters_)};
    CheckOutputShape(model.spec);
    return model;
  }

 private:
  // The graph's name, unless it is PyTorch's generic "main_graph": then the file's stem.
  static std::string ModelName(const onnx::GraphProto& graph, const std::string& path) {
    if (!graph.name().empty() && graph.name() != "main_graph") return graph.name();
    return std::filesystem::path(path).stem().string();
  }

  FeatureShape ReadInput(const onnx::GraphProto& graph) {
    std::vector<const onnx::ValueInfoProto*> inputs;
    for (const auto& input : graph.input()) {
      bool is_initializer = false;
      for (const auto& tensor : graph.initializer()) is_initializer |= tensor.name() == input.name();
      if (!is_initializer) inputs.push_back(&input);
    }
    if (inputs.size() != 1) {
      throw std::runtime_error("'" + path_ + "' has " + std::to_string(inputs.size()) +
                               " graph inputs, expected 1 (image)");
    }
    const auto& type = inputs[0]->type().tensor_type();
    if (type.elem_type() != onnx::TensorProto::FLOAT) {
      throw std::runtime_error("graph input '" + inputs[0]->name() + "' has data type " +
                               std::to_string(type.elem_type()) + ", only float32 (1) is supported");
    }
    std::vector<int64_t> dims;
    for (const auto& dim : type.shape().dim()) dims.push_back(dim.has_dim_value() ? dim.dim_value() : -1);
    const bool valid_rank = dims.size() == 4 || dims.size() == 2;
    bool known = valid_rank;
    for (size_t i = 1; i < dims.size(); ++i) known &= dims[i] > 0;
    if (!known) {
      throw std::runtime_error("graph input '" + inputs[0]->name() + "' has shape " + DimsToString(dims) +
                               ", expected [N, c, h, w] or [N, c] with known c, h, w");
    }
    input_name_ = inputs[0]->name();
    flat_ = dims.size() == 2;
    return flat_ ? FeatureShape{static_cast<int>(dims[1]), 1, 1}
                 : FeatureShape{static_cast<int>(dims[1]), static_cast<int>(dims[2]),
                                static_cast<int>(dims[3])};
  }

  int LastLinearNode() const {
    for (int i = graph_.node_size() - 1; i >= 0; --i) {
      const std::string& op = graph_.node(i).op_type();
      if (op == "Gemm" || op == "MatMul") return i;
    }
    return -1;
  }

  // An eval-mode export has no Dropout node; the training description keeps
  // PULP-Frontnet's Dropout(0.5) between Flatten and the last Linear.
  void InsertFrontnetDropout() {
    const ModelSpec spec = builder_.Build();
    if (!spec.layers.empty() && spec.layers.back().kind == LayerKind::kFlatten) {
      builder_.Dropout("dropout", kFrontnetDropout);
      parameters_.emplace_back();
    }
  }

  FeatureShape Current() const { return builder_.Build().output(); }

  const onnx::TensorProto& Constant(const onnx::NodeProto& node, int input) const {
    if (input >= node.input_size() || node.input(input).empty()) {
      throw std::runtime_error(Describe(node) + ": missing input " + std::to_string(input));
    }
    const auto it = constants_.find(node.input(input));
    if (it == constants_.end()) {
      throw std::runtime_error(Describe(node) + ": input '" + node.input(input) +
                               "' is not an initializer (missing data: truncated or corrupt file?)");
    }
    return *it->second;
  }

  bool HasInput(const onnx::NodeProto& node, int input) const {
    return input < node.input_size() && !node.input(input).empty();
  }

  // Reads an initializer that must have exactly `want` dims into a tensor of `shape`.
  static Tensor ToTensor(const onnx::TensorProto& tensor, const std::vector<int64_t>& want, Shape shape,
                         const std::string& user) {
    const std::vector<int64_t> dims(tensor.dims().begin(), tensor.dims().end());
    if (dims != want) {
      throw std::runtime_error("initializer '" + tensor.name() + "' has shape " + DimsToString(dims) +
                               " but " + user + " needs " + DimsToString(want));
    }
    const std::vector<float> values = FloatValues(tensor);
    CheckPlausible(tensor.name(), values, user);
    Tensor result(shape);
    std::memcpy(result.data(), values.data(), values.size() * sizeof(float));
    return result;
  }

  void RequireSpatial(const onnx::NodeProto& node) const {
    if (flat_) throw std::runtime_error(Describe(node) + " follows a Flatten: needs an [N, c, h, w] input");
  }

  // Adds the layer(s) of node `i`; returns the index of the last node consumed.
  int AddNode(int i) {
    const onnx::NodeProto& node = graph_.node(i);
    const std::string& op = node.op_type();
    int last = i;
    if (op == "Conv") {
      AddConv(node, i);
    } else if (op == "BatchNormalization") {
      AddBatchNorm(node, i);
    } else if (op == "Relu") {
      builder_.ReLU(ModuleName(node, i));
      parameters_.emplace_back();
    } else if (op == "MaxPool") {
      AddMaxPool(node, i);
    } else if (op == "Flatten") {
      if (IntAttribute(node, "axis", 1) != 1) {
        throw std::runtime_error(Describe(node) + ": unsupported axis " +
                                 std::to_string(IntAttribute(node, "axis", 1)) + " (only 1)");
      }
      builder_.Flatten(ModuleName(node, i));
      parameters_.emplace_back();
      flat_ = true;
    } else if (op == "Dropout") {
      AddDropout(node, i);
    } else if (op == "Gemm") {
      AddGemm(node, i);
    } else if (op == "MatMul") {
      last = AddMatMul(node, i);
    } else {
      throw std::runtime_error("unsupported operator " + op + " (node '" + node.name() + "') in '" + path_ +
                               "'; supported: Conv, BatchNormalization, Relu, MaxPool, Flatten, "
                               "Dropout, Gemm, MatMul+Add");
    }
    current_ = graph_.node(last).output(0);
    return last;
  }

  void AddConv(const onnx::NodeProto& node, int index) {
    RequireSpatial(node);
    RequireNoAutoPad(node);
    RequireAllOnes(node, "dilations");
    if (IntAttribute(node, "group", 1) != 1) {
      throw std::runtime_error(Describe(node) + ": unsupported group " +
                               std::to_string(IntAttribute(node, "group", 1)) + " (only 1)");
    }
    const onnx::TensorProto& weight = Constant(node, 1);
    if (weight.dims_size() != 4) {
      throw std::runtime_error("initializer '" + weight.name() + "' has shape " +
                               DimsToString({weight.dims().begin(), weight.dims().end()}) +
                               " but " + Describe(node) + " needs a 4-d [out, in, k, k] weight");
    }
    const int out = static_cast<int>(weight.dims(0));
    const int kernel = UniformValue(node, "kernel_shape",
                                    IntsAttribute(node, "kernel_shape", {weight.dims(2), weight.dims(3)}));
    const int stride = UniformValue(node, "strides", IntsAttribute(node, "strides", {1, 1}));
    const int padding = UniformValue(node, "pads", IntsAttribute(node, "pads", {0, 0, 0, 0}));
    const int in = Current().c;
    const bool has_bias = HasInput(node, 2);
    const std::string name = LayerName(weight.name(), node, index);
    LayerParameters p;
    p.weight = ToTensor(weight, {out, in, kernel, kernel}, {out, in, kernel, kernel}, Describe(node));
    if (has_bias) p.bias = ToTensor(Constant(node, 2), {out}, {out, 1, 1, 1}, Describe(node));
    builder_.Conv2d(name, out, kernel, stride, padding, has_bias);
    parameters_.push_back(std::move(p));
  }

  void AddBatchNorm(const onnx::NodeProto& node, int index) {
    RequireSpatial(node);
    const float epsilon = FloatAttribute(node, "epsilon", kBatchNormEps);
    if (!(std::abs(epsilon - kBatchNormEps) <= 1e-9f)) {  // written so that NaN is refused too
      throw std::runtime_error(Describe(node) + ": unsupported epsilon " + FormatFloat(epsilon) +
                               " (nanotune's BatchNorm2d uses 1e-5)");
    }
    const int c = Current().c;
    const std::string user = Describe(node);
    LayerParameters p;
    p.weight = ToTensor(Constant(node, 1), {c}, {c, 1, 1, 1}, user);
    p.bias = ToTensor(Constant(node, 2), {c}, {c, 1, 1, 1}, user);
    p.running_mean = ToTensor(Constant(node, 3), {c}, {c, 1, 1, 1}, user);
    p.running_var = ToTensor(Constant(node, 4), {c}, {c, 1, 1, 1}, user);
    for (int k = 0; k < c; ++k) {
      if (!(p.running_var[k] >= 0.0f)) {
        throw std::runtime_error("initializer '" + Constant(node, 4).name() + "' (running variance of " + user +
                                 ") holds " + FormatFloat(p.running_var[k]) + " at element " + std::to_string(k) +
                                 ": a variance is never negative (corrupt model?)");
      }
    }
    builder_.BatchNorm2d(LayerName(Constant(node, 1).name(), node, index));
    parameters_.push_back(std::move(p));
  }

  void AddMaxPool(const onnx::NodeProto& node, int index) {
    RequireSpatial(node);
    RequireNoAutoPad(node);
    RequireAllOnes(node, "dilations");
    if (IntAttribute(node, "ceil_mode", 0) != 0 || IntAttribute(node, "storage_order", 0) != 0) {
      throw std::runtime_error(Describe(node) + ": unsupported ceil_mode/storage_order (only 0)");
    }
    for (int64_t pad : IntsAttribute(node, "pads", {})) {
      if (pad != 0) throw std::runtime_error(Describe(node) + ": unsupported non-zero pads");
    }
    const int kernel = UniformValue(node, "kernel_shape", IntsAttribute(node, "kernel_shape", {}));
    const int stride = UniformValue(node, "strides", IntsAttribute(node, "strides", {1, 1}));
    builder_.MaxPool2d(ModuleName(node, index), kernel, stride);
    parameters_.emplace_back();
  }

  void AddDropout(const onnx::NodeProto& node, int index) {
    // Opset < 12 keeps the ratio as an attribute, later opsets as an optional input.
    float ratio = FloatAttribute(node, "ratio", kFrontnetDropout);
    if (HasInput(node, 1)) {
      const std::vector<float> values = FloatValues(Constant(node, 1));
      if (values.size() != 1) throw std::runtime_error(Describe(node) + ": ratio is not a scalar");
      ratio = values[0];
    }
    builder_.Dropout(ModuleName(node, index), ratio);
    parameters_.emplace_back();
  }

  void RequireFlat(const onnx::NodeProto& node) const {
    if (!flat_) throw std::runtime_error(Describe(node) + " needs a flattened [N, features] input");
  }

  void AddGemm(const onnx::NodeProto& node, int index) {
    RequireFlat(node);
    if (FloatAttribute(node, "alpha", 1.0f) != 1.0f || FloatAttribute(node, "beta", 1.0f) != 1.0f ||
        IntAttribute(node, "transA", 0) != 0 || IntAttribute(node, "transB", 0) != 1) {
      throw std::runtime_error(Describe(node) + ": only alpha = beta = 1, transA = 0, transB = 1 is supported");
    }
    const onnx::TensorProto& weight = Constant(node, 1);
    if (weight.dims_size() != 2) {
      throw std::runtime_error("initializer '" + weight.name() + "' has shape " +
                               DimsToString({weight.dims().begin(), weight.dims().end()}) + " but " +
                               Describe(node) + " needs a 2-d [out, in] weight");
    }
    const int out = static_cast<int>(weight.dims(0));
    const int in = Current().c;
    LayerParameters p;
    p.weight = ToTensor(weight, {out, in}, {out, in, 1, 1}, Describe(node));
    const bool has_bias = HasInput(node, 2);
    if (has_bias) p.bias = ToTensor(Constant(node, 2), {out}, {out, 1, 1, 1}, Describe(node));
    builder_.Linear(LayerName(weight.name(), node, index), out, has_bias);
    parameters_.push_back(std::move(p));
  }

  // MatMul(x, W[in, out]) optionally followed by Add(., b[out]): a Linear layer with the
  // weight transposed to PyTorch's [out, in]. Returns the index of the last node used.
  int AddMatMul(const onnx::NodeProto& node, int index) {
    RequireFlat(node);
    const onnx::TensorProto& weight = Constant(node, 1);
    const int in = Current().c;
    const int out = weight.dims_size() == 2 ? static_cast<int>(weight.dims(1)) : 0;
    const Tensor transposed = ToTensor(weight, {in, out}, {in, out, 1, 1}, Describe(node));
    LayerParameters p;
    p.weight = Tensor({out, in, 1, 1});
    for (int o = 0; o < out; ++o) {
      for (int k = 0; k < in; ++k) p.weight[int64_t{o} * in + k] = transposed[int64_t{k} * out + o];
    }
    int last = index;
    if (index + 1 < graph_.node_size()) {
      const onnx::NodeProto& add = graph_.node(index + 1);
      if (add.op_type() == "Add" && add.input_size() == 2 && add.input(0) == node.output(0) &&
          constants_.count(add.input(1))) {
        p.bias = ToTensor(Constant(add, 1), {out}, {out, 1, 1, 1}, Describe(add));
        last = index + 1;
      }
    }
    builder_.Linear(ModuleName(node, index), out, !p.bias.empty());
    parameters_.push_back(std::move(p));
    return last;
  }

  void CheckOutputShape(const ModelSpec& spec) const {
    const auto& shape = graph_.output(0).type().tensor_type().shape();
    std::vector<int64_t> want = {-1, spec.output().c};
    if (!flat_) want = {-1, spec.output().c, spec.output().h, spec.output().w};
    bool consistent = shape.dim_size() == 0 || shape.dim_size() == static_cast<int>(want.size());
    for (int i = 1; consistent && i < shape.dim_size(); ++i) {
      consistent = !shape.dim(i).has_dim_value() || shape.dim(i).dim_value() == want[i];
    }
    if (!consistent) {
      std::vector<int64_t> dims;
      for (const auto& dim : shape.dim()) dims.push_back(dim.has_dim_value() ? dim.dim_value() : -1);
      throw std::runtime_error("graph output '" + graph_.output(0).name() + "' is declared " +
                               DimsToString(dims) + " but the layers produce " + DimsToString(want) +
                               " (inconsistent graph)");
    }
  }

  // Declaration order matters: builder_'s initialiser calls ReadInput, which sets
  // input_name_ and flat_ and reads path_.
  const onnx::GraphProto& graph_;
  std::string path_;
  std::string input_name_;
  bool flat_ = false;  // after Flatten: [N, features] rather than [N, c, h, w]
  ModelSpecBuilder builder_;
  std::vector<LayerParameters> parameters_;
  std::map<std::string, const onnx::TensorProto*> constants_;  // initializers and Constant outputs
  std::string current_;  // the tensor the next node must consume
};

// ---------------------------------------------------------------------------------
// Export

// PyTorch's scope-style node names: "features.2" + "Relu" -> "/features/features.2/Relu";
// the functional flatten is a top-level "/Flatten".
std::string NodeName(const std::string& layer, const std::string& op) {
  if (op == "Flatten" && layer == "flatten") return "/Flatten";
  // Appends piecewise: `"/" + std::string&&` trips GCC 12's false -Wrestrict positive.
  std::string name;
  for (size_t dot = layer.find('.'); dot != std::string::npos; dot = layer.find('.', dot + 1)) {
    name.append("/").append(layer, 0, dot);
  }
  return name.append("/").append(layer).append("/").append(op);
}

void AddInitializer(onnx::GraphProto& graph, const std::string& name, const std::vector<int64_t>& dims,
                    const Tensor& tensor) {
  onnx::TensorProto* proto = graph.add_initializer();
  proto->set_name(name);
  proto->set_data_type(onnx::TensorProto::FLOAT);
  for (int64_t d : dims) proto->add_dims(d);
  proto->set_raw_data(tensor.data(), tensor.size() * sizeof(float));
}

void AddInts(onnx::NodeProto& node, const std::string& name, const std::vector<int64_t>& values) {
  onnx::AttributeProto* attribute = node.add_attribute();
  attribute->set_name(name);
  attribute->set_type(onnx::AttributeProto::INTS);
  for (int64_t v : values) attribute->add_ints(v);
}

void AddInt(onnx::NodeProto& node, const std::string& name, int64_t value) {
  onnx::AttributeProto* attribute = node.add_attribute();
  attribute->set_name(name);
  attribute->set_type(onnx::AttributeProto::INT);
  attribute->set_i(value);
}

void AddFloat(onnx::NodeProto& node, const std::string& name, float value) {
  onnx::AttributeProto* attribute = node.add_attribute();
  attribute->set_name(name);
  attribute->set_type(onnx::AttributeProto::FLOAT);
  attribute->set_f(value);
}

void SetTensorType(onnx::ValueInfoProto& value, const std::string& name, const std::vector<int64_t>& dims) {
  value.set_name(name);
  auto* type = value.mutable_type()->mutable_tensor_type();
  type->set_elem_type(onnx::TensorProto::FLOAT);
  auto* dim_n = type->mutable_shape()->add_dim();
  dim_n->set_dim_param("N");
  for (int64_t d : dims) type->mutable_shape()->add_dim()->set_dim_value(d);
}

onnx::ModelProto ToProto(const Model& model) {
  const ModelSpec& spec = model.spec;
  onnx::ModelProto proto;
  proto.set_ir_version(kIrVersion);
  proto.set_producer_name("nanotune");
  proto.set_producer_version("0.1.0");
  auto* opset = proto.add_opset_import();
  opset->set_domain("");
  opset->set_version(kOpsetVersion);
  onnx::GraphProto& graph = *proto.mutable_graph();
  graph.set_name(spec.name.empty() ? "nanotune" : spec.name);  // the checker needs a graph name
  SetTensorType(*graph.add_input(), kInputName, {spec.input.c, spec.input.h, spec.input.w});

  int last_emitted = -1;
  for (int i = 0; i < static_cast<int>(spec.layers.size()); ++i) {
    if (spec.layers[i].kind != LayerKind::kDropout) last_emitted = i;
  }
  if (last_emitted < 0) throw std::runtime_error("model '" + spec.name + "' has no layers to export");

  std::string current = kInputName;
  bool flat = false;
  for (int i = 0; i <= last_emitted; ++i) {
    const LayerSpec& layer = spec.layers[i];
    const LayerParameters& p = model.layers[i];
    if (layer.kind == LayerKind::kDropout) continue;  // an inference graph: Dropout is the identity
    onnx::NodeProto& node = *graph.add_node();
    node.add_input(current);
    const std::string& n = layer.name;
    const int64_t k = layer.kernel, s = layer.stride, pad = layer.padding;
    switch (layer.kind) {
      case LayerKind::kConv2d:
        node.set_op_type("Conv");
        node.add_input(n + ".weight");
        AddInitializer(graph, n + ".weight", {layer.output.c, layer.input.c, k, k}, p.weight);
        if (layer.has_bias) {
          node.add_input(n + ".bias");
          AddInitializer(graph, n + ".bias", {layer.output.c}, p.bias);
        }
        AddInts(node, "dilations", {1, 1});
        AddInt(node, "group", 1);
        AddInts(node, "kernel_shape", {k, k});
        AddInts(node, "pads", {pad, pad, pad, pad});
        AddInts(node, "strides", {s, s});
        break;
      case LayerKind::kBatchNorm2d: {
        node.set_op_type("BatchNormalization");
        const std::pair<const char*, const Tensor*> tensors[] = {
            {".weight", &p.weight}, {".bias", &p.bias}, {".running_mean", &p.running_mean},
            {".running_var", &p.running_var}};
        for (const auto& [suffix, tensor] : tensors) {
          node.add_input(n + suffix);
          AddInitializer(graph, n + suffix, {layer.input.c}, *tensor);
        }
        AddFloat(node, "epsilon", kBatchNormEps);
        AddFloat(node, "momentum", kOnnxBatchNormMomentum);
        break;
      }
      case LayerKind::kReLU:
        node.set_op_type("Relu");
        break;
      case LayerKind::kMaxPool2d:
        node.set_op_type("MaxPool");
        AddInt(node, "ceil_mode", 0);
        AddInts(node, "dilations", {1, 1});
        AddInts(node, "kernel_shape", {k, k});
        AddInts(node, "pads", {0, 0, 0, 0});
        AddInts(node, "strides", {s, s});
        break;
      case LayerKind::kFlatten:
        node.set_op_type("Flatten");
        AddInt(node, "axis", 1);
        flat = true;
        break;
      case LayerKind::kLinear:
        if (!flat) {
          throw std::runtime_error("Linear layer '" + n + "' is not preceded by a Flatten: cannot export as Gemm");
        }
        node.set_op_type("Gemm");
        node.add_input(n + ".weight");
        AddInitializer(graph, n + ".weight", {layer.output.c, layer.input.count()}, p.weight);
        if (layer.has_bias) {
          node.add_input(n + ".bias");
          AddInitializer(graph, n + ".bias", {layer.output.c}, p.bias);
        }
        AddFloat(node, "alpha", 1.0f);
        AddFloat(node, "beta", 1.0f);
        AddInt(node, "transB", 1);
        break;
      case LayerKind::kDropout:
        break;
    }
    node.set_name(NodeName(n, node.op_type()));
    current = i == last_emitted ? std::string(kOutputName) : node.name() + "_output_0";
    node.add_output(current);
  }
  const FeatureShape out = spec.output();
  SetTensorType(*graph.add_output(), kOutputName,
                flat ? std::vector<int64_t>{out.c} : std::vector<int64_t>{out.c, out.h, out.w});
  return proto;
}

// No model with a NaN or an infinity is ever written: it would predict NaN everywhere.
void CheckFiniteParameters(const Model& model, const std::string& path) {
  for (size_t i = 0; i < model.layers.size(); ++i) {
    const LayerParameters& p = model.layers[i];
    for (const auto& [tensor, what] : {std::pair{&p.weight, "weight"}, {&p.bias, "bias"},
                                       {&p.running_mean, "running mean"}, {&p.running_var, "running variance"}}) {
      for (int64_t k = 0; k < tensor->size(); ++k) {
        if (!std::isfinite((*tensor)[k])) {
          throw std::runtime_error("refusing to write '" + path + "': the " + what + " of layer '" +
                                   model.spec.layers.at(i).name + "' holds " + FormatFloat((*tensor)[k]) +
                                   " at element " + std::to_string(k));
        }
      }
    }
  }
}

// The integer model file (quant/int_model_file.h, kIntModelMagic) starts with these
// bytes; nn comes before quant, so they are restated here rather than included. Given
// where ONNX is expected it failed as "the protobuf is truncated or corrupt".
constexpr char kIntModelMagic[4] = {'N', 'T', 'Q', 'M'};

// Throws naming the file and the flag that reads it when `in` holds an integer model;
// leaves `in` at its start either way.
void RefuseIntegerModel(std::ifstream& in, const std::string& path) {
  char head[sizeof kIntModelMagic] = {};
  in.read(head, sizeof head);
  const bool integer_model = in.gcount() == sizeof head && std::memcmp(head, kIntModelMagic, sizeof head) == 0;
  in.clear();
  in.seekg(0);
  if (integer_model) {
    throw std::runtime_error("'" + path +
                             "' is a nanotune integer model (.ntq), not ONNX: `evaluate --precision int8 --model "
                             "FILE` reads it; other commands take the ONNX model it was made from");
  }
}

}  // namespace

Model ImportOnnx(const std::string& path) {
  std::error_code error;
  if (!std::filesystem::is_regular_file(path, error)) {
    throw std::runtime_error("ONNX file '" + path + "' does not exist or is not a regular file");
  }
  std::ifstream in(path, std::ios::binary);
  if (!in) throw std::runtime_error("cannot open ONNX file '" + path + "' for reading");
  RefuseIntegerModel(in, path);
  onnx::ModelProto proto;
  if (!proto.ParseFromIstream(&in)) {
    throw std::runtime_error("'" + path + "' is not a valid ONNX model: the protobuf is truncated or corrupt");
  }
  if (!proto.has_graph() || proto.graph().node_size() == 0) {
    throw std::runtime_error("'" + path + "' holds no graph nodes (truncated or corrupt file?)");
  }
  Model model = Importer(proto.graph(), path).Run();
  CheckModelShapes(model);
  return model;
}

void ExportOnnx(const Model& model, const std::string& path, Overwrite overwrite) {
  CheckModelShapes(model);
  CheckFiniteParameters(model, path);
  const onnx::ModelProto proto = ToProto(model);
  try {
    onnx::checker::check_model(proto);
  } catch (const std::exception& e) {
    throw std::runtime_error("exported model '" + model.spec.name + "' fails onnx::checker: " + e.what());
  }
  std::string bytes;
  if (!proto.SerializeToString(&bytes)) {
    throw std::runtime_error("cannot serialise model '" + model.spec.name + "' for '" + path + "'");
  }
  WriteFileAtomically(path, bytes, overwrite);
}

}  // namespace nanotune::nn
