// ONNX import and export: the real PULP-Frontnet file, round trips, onnx::checker, and
// the errors a broken file must produce.
#ifndef ONNX_ML
#define ONNX_ML 1
#endif
#ifndef ONNX_NAMESPACE
#define ONNX_NAMESPACE onnx
#endif

#include "core/nn/onnx_io.h"

#include <cstring>
#include <filesystem>
#include <fstream>
#include <iterator>
#include <limits>
#include <stdexcept>
#include <string>
#include <utility>
#include <vector>

#include <gmock/gmock.h>
#include <gtest/gtest.h>
#include <onnx/checker.h>
#include <onnx/onnx_pb.h>
#include <unistd.h>

#include "test/core_nn/reference_inputs_util.h"

namespace nanotune::nn {
namespace {

using ::testing::AllOf;
using ::testing::HasSubstr;

// Per process: ctest runs this suite at several CPU levels at once.
std::string TempPath(const std::string& name) {
  return ::testing::TempDir() + "/nanotune_onnx_" + std::to_string(::getpid()) + "_" + name;
}

onnx::ModelProto LoadProto(const std::string& path) {
  std::ifstream in(path, std::ios::binary);
  onnx::ModelProto proto;
  EXPECT_TRUE(proto.ParseFromIstream(&in)) << path;
  return proto;
}

void SaveProto(const onnx::ModelProto& proto, const std::string& path) {
  std::ofstream out(path, std::ios::binary | std::ios::trunc);
  ASSERT_TRUE(proto.SerializeToOstream(&out));
}

std::string ImportError(const std::string& path) {
  try {
    ImportOnnx(path);
  } catch (const std::runtime_error& e) {
    return e.what();
  }
  ADD_FAILURE() << "ImportOnnx(" << path << ") did not throw";
  return "";
}

void ExpectSameSpec(const ModelSpec& actual, const ModelSpec& expected) {
  EXPECT_EQ(actual.name, expected.name);
  EXPECT_EQ(actual.input, expected.input);
  ASSERT_EQ(actual.layers.size(), expected.layers.size());
  for (size_t i = 0; i < expected.layers.size(); ++i) {
    const LayerSpec& a = actual.layers[i];
    const LayerSpec& e = expected.layers[i];
    SCOPED_TRACE("layer " + std::to_string(i) + " " + e.name);
    EXPECT_EQ(a.kind, e.kind);
    EXPECT_EQ(a.name, e.name);
    EXPECT_EQ(a.input, e.input);
    EXPECT_EQ(a.output, e.output);
    EXPECT_EQ(a.kernel, e.kernel);
    EXPECT_EQ(a.stride, e.stride);
    EXPECT_EQ(a.padding, e.padding);
    EXPECT_EQ(a.has_bias, e.has_bias);
    EXPECT_EQ(a.dropout_p, e.dropout_p);
  }
}

bool BitIdentical(const Tensor& a, const Tensor& b) {
  return a.shape() == b.shape() && a.size() == b.size() &&
         (a.empty() || std::memcmp(a.data(), b.data(), a.size() * sizeof(float)) == 0);
}

void ExpectSameTensors(const Model& actual, const Model& expected) {
  ASSERT_EQ(actual.layers.size(), expected.layers.size());
  for (size_t i = 0; i < expected.layers.size(); ++i) {
    SCOPED_TRACE("layer " + expected.spec.layers[i].name);
    EXPECT_TRUE(BitIdentical(actual.layers[i].weight, expected.layers[i].weight));
    EXPECT_TRUE(BitIdentical(actual.layers[i].bias, expected.layers[i].bias));
    EXPECT_TRUE(BitIdentical(actual.layers[i].running_mean, expected.layers[i].running_mean));
    EXPECT_TRUE(BitIdentical(actual.layers[i].running_var, expected.layers[i].running_var));
  }
}

const Model& RealModel() {
  static const Model model = ImportOnnx(test_data::SharedModelPath());
  return model;
}

TEST(OnnxImportTest, RealModelHasFrontnetSpec) {
  ExpectSameSpec(RealModel().spec, FrontnetSpec());
}

// DESIGN.md's layer table, counted by hand: every conv is bias-free and followed by BN.
TEST(OnnxImportTest, RealModelParametersAndMacsMatchTheDesignTable) {
  struct Conv {
    int cin, cout, k, hout, wout;
  };
  const Conv convs[] = {{1, 32, 5, 48, 80},  {32, 32, 3, 12, 20}, {32, 32, 3, 12, 20}, {32, 64, 3, 6, 10},
                        {64, 64, 3, 6, 10},  {64, 128, 3, 3, 5},  {128, 128, 3, 3, 5}};
  int64_t parameters = 0, macs = 0;
  for (const Conv& c : convs) {
    parameters += int64_t{c.cout} * c.cin * c.k * c.k + 2 * c.cout;  // weight + BN gamma, beta
    macs += int64_t{c.cout} * c.hout * c.wout * c.cin * c.k * c.k;
  }
  parameters += 1920 * 4 + 4;
  macs += 1920 * 4;
  EXPECT_EQ(parameters, 304356);
  EXPECT_EQ(macs, 14138880);
  EXPECT_EQ(RealModel().spec.ParameterCount(), parameters);
  EXPECT_EQ(RealModel().spec.ForwardMacs(), macs);
}

TEST(OnnxImportTest, RealModelTensorsHaveDocumentedShapesAndPlausibleValues) {
  const Model& model = RealModel();
  EXPECT_NO_THROW(CheckModelShapes(model));
  const LayerParameters& conv0 = model.layers[model.spec.IndexOf("features.0")];
  EXPECT_EQ(conv0.weight.shape(), (Shape{32, 1, 5, 5}));
  EXPECT_TRUE(conv0.bias.empty());
  const LayerParameters& bn = model.layers[model.spec.IndexOf("features.20")];
  EXPECT_EQ(bn.running_var.shape(), (Shape{128, 1, 1, 1}));
  for (int64_t i = 0; i < bn.running_var.size(); ++i) EXPECT_GT(bn.running_var[i], 0.0f);
  const LayerParameters& fc = model.layers[model.spec.IndexOf("fc")];
  EXPECT_EQ(fc.weight.shape(), (Shape{4, 1920, 1, 1}));
  EXPECT_EQ(fc.bias.shape(), (Shape{4, 1, 1, 1}));
  // A trained network: the weights are not all zero.
  EXPECT_GT(fc.weight.flat().squaredNorm(), 0.0f);
}

TEST(OnnxImportTest, ReadsFloatDataAsWellAsRawData) {
  onnx::ModelProto proto = LoadProto(test_data::SharedModelPath());
  for (auto& tensor : *proto.mutable_graph()->mutable_initializer()) {
    const std::string raw = tensor.raw_data();
    ASSERT_EQ(raw.size() % sizeof(float), 0u);
    for (size_t i = 0; i < raw.size(); i += sizeof(float)) {
      float value;
      std::memcpy(&value, raw.data() + i, sizeof(float));
      tensor.add_float_data(value);
    }
    tensor.clear_raw_data();
  }
  proto.mutable_graph()->set_name("frontnet160x32");  // a graph name other than main_graph is kept
  const std::string path = TempPath("float_data.onnx");
  SaveProto(proto, path);
  const Model model = ImportOnnx(path);
  ExpectSameSpec(model.spec, RealModel().spec);
  ExpectSameTensors(model, RealModel());
}

TEST(OnnxExportTest, RoundTripIsBitIdenticalAndPassesChecker) {
  const std::string path = TempPath("round_trip.onnx");
  ExportOnnx(RealModel(), path);
  EXPECT_FALSE(std::filesystem::exists(path + ".tmp"));
  EXPECT_NO_THROW(onnx::checker::check_model(path));
  const Model again = ImportOnnx(path);
  ExpectSameSpec(again.spec, RealModel().spec);
  ExpectSameTensors(again, RealModel());
}

// The export follows PyTorch's layout: same opset, nodes, tensor names and initializers
// as the file PyTorch wrote for the same network.
TEST(OnnxExportTest, MatchesPyTorchGraphLayout) {
  const std::string path = TempPath("layout.onnx");
  ExportOnnx(RealModel(), path);
  const onnx::ModelProto ours = LoadProto(path);
  const onnx::ModelProto torch = LoadProto(test_data::SharedModelPath());
  EXPECT_EQ(ours.ir_version(), 7);
  ASSERT_EQ(ours.opset_import_size(), 1);
  EXPECT_EQ(ours.opset_import(0).version(), 13);
  ASSERT_EQ(ours.graph().node_size(), torch.graph().node_size());
  for (int i = 0; i < torch.graph().node_size(); ++i) {
    const auto& a = ours.graph().node(i);
    const auto& b = torch.graph().node(i);
    SCOPED_TRACE(b.name());
    EXPECT_EQ(a.op_type(), b.op_type());
    EXPECT_EQ(a.name(), b.name());
    EXPECT_EQ(std::vector<std::string>(a.input().begin(), a.input().end()),
              std::vector<std::string>(b.input().begin(), b.input().end()));
    EXPECT_EQ(std::vector<std::string>(a.output().begin(), a.output().end()),
              std::vector<std::string>(b.output().begin(), b.output().end()));
    ASSERT_EQ(a.attribute_size(), b.attribute_size());
    for (int j = 0; j < b.attribute_size(); ++j) {
      EXPECT_EQ(a.attribute(j).SerializeAsString(), b.attribute(j).SerializeAsString()) << b.attribute(j).name();
    }
  }
  ASSERT_EQ(ours.graph().initializer_size(), torch.graph().initializer_size());
  for (int i = 0; i < torch.graph().initializer_size(); ++i) {
    const auto& a = ours.graph().initializer(i);
    const auto& b = torch.graph().initializer(i);
    EXPECT_EQ(a.name(), b.name());
    EXPECT_EQ(std::vector<int64_t>(a.dims().begin(), a.dims().end()),
              std::vector<int64_t>(b.dims().begin(), b.dims().end()));
    EXPECT_EQ(a.raw_data(), b.raw_data()) << b.name();
  }
  EXPECT_EQ(ours.graph().input(0).SerializeAsString(), torch.graph().input(0).SerializeAsString());
  EXPECT_EQ(ours.graph().output(0).SerializeAsString(), torch.graph().output(0).SerializeAsString());
}

TEST(OnnxExportTest, FailedExportLeavesExistingFileUntouched) {
  const std::string path = TempPath("keep.onnx");
  ExportOnnx(RealModel(), path);
  const auto size_before = std::filesystem::file_size(path);
  Model broken = RealModel();
  broken.layers[0].weight = Tensor({32, 1, 3, 3});
  EXPECT_THROW(ExportOnnx(broken, path), std::invalid_argument);
  EXPECT_EQ(std::filesystem::file_size(path), size_before);
  EXPECT_NO_THROW(ImportOnnx(path));
  EXPECT_THROW(ExportOnnx(RealModel(), TempPath("no_such_dir/model.onnx")), std::runtime_error);
}

TEST(OnnxExportTest, InitialisedModelRoundTrips) {
  const Model model = InitModel(FrontnetSpec(), 7);
  const std::string path = TempPath("init.onnx");
  ExportOnnx(model, path);
  const Model again = ImportOnnx(path);
  ExpectSameSpec(again.spec, model.spec);
  ExpectSameTensors(again, model);
}

TEST(OnnxImportErrorTest, MissingFile) {
  EXPECT_THAT(ImportError(TempPath("does_not_exist.onnx")), HasSubstr("does not exist"));
}

TEST(OnnxImportErrorTest, TruncatedFile) {
  std::ifstream in(test_data::SharedModelPath(), std::ios::binary);
  const std::string bytes((std::istreambuf_iterator<char>(in)), std::istreambuf_iterator<char>());
  const std::string path = TempPath("truncated.onnx");
  {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write(bytes.data(), bytes.size() / 2);
  }
  EXPECT_THAT(ImportError(path), AllOf(HasSubstr(path), HasSubstr("truncated")));
}

// The integer model file's magic (quant/int_model_file.h: kIntModelMagic, docs/quant.md)
// and a version: a .ntq given where ONNX is expected said "the protobuf is truncated".
TEST(OnnxImportErrorTest, AnIntegerModelIsNamedAsOneWithTheFlagThatReadsIt) {
  const std::string path = TempPath("model.ntq");
  {
    std::ofstream out(path, std::ios::binary | std::ios::trunc);
    out.write("NTQM\x01\x00\x00\x00 rest of an integer model", 33);
  }
  const std::string error = ImportError(path);
  EXPECT_THAT(error, AllOf(HasSubstr(path), HasSubstr("integer model"), HasSubstr("--precision int8")));
  EXPECT_THAT(error, ::testing::Not(HasSubstr("protobuf")));
}

// NaN fails every comparison: `|eps - 1e-5| > 1e-9` let it through and the layer used
// 1e-5, where ONNX Runtime computes NaN. It is refused like any other epsilon.
TEST(OnnxImportErrorTest, ABatchNormEpsilonOfNanOrBelowZeroIsRefused) {
  for (const float epsilon : {std::numeric_limits<float>::quiet_NaN(), -1e-5f}) {
    onnx::ModelProto proto = LoadProto(test_data::SharedModelPath());
    bool changed = false;  // the first batch norm's
    for (auto& node : *proto.mutable_graph()->mutable_node()) {
      if (node.op_type() != "BatchNormalization" || changed) continue;
      changed = true;
      bool set = false;
      for (auto& attribute : *node.mutable_attribute()) {
        if (attribute.name() == "epsilon") {
          attribute.set_f(epsilon);
          set = true;
        }
      }
      if (!set) {
        auto* attribute = node.add_attribute();
        attribute->set_name("epsilon");
        attribute->set_type(onnx::AttributeProto::FLOAT);
        attribute->set_f(epsilon);
      }
    }
    ASSERT_TRUE(changed) << "the shared model has a batch norm";
    const std::string path = TempPath("bn_epsilon.onnx");
    SaveProto(proto, path);
    EXPECT_THAT(ImportError(path), HasSubstr("unsupported epsilon")) << epsilon;
  }
}

// An opset-13 model whose graph has float input "image" and output "pose" of these shapes.
onnx::ModelProto TinyModel(const std::vector<int64_t>& input_dims, const std::vector<int64_t>& output_dims) {
  onnx::ModelProto proto;
  proto.set_ir_version(7);
  proto.add_opset_import()->set_version(13);
  auto* graph = proto.mutable_graph();
  graph->set_name("tiny");
  const std::pair<onnx::ValueInfoProto*, const std::vector<int64_t>*> values[] = {
      {graph->add_input(), &input_dims}, {graph->add_output(), &output_dims}};
  for (const auto& [value, dims] : values) {
    auto* type = value->mutable_type()->mutable_tensor_type();
    type->set_elem_type(onnx::TensorProto::FLOAT);
    for (int64_t d : *dims) type->mutable_shape()->add_dim()->set_dim_value(d);
  }
  graph->mutable_input(0)->set_name("image");
  graph->mutable_output(0)->set_name("pose");
  return proto;
}

onnx::NodeProto* AddNode(onnx::ModelProto& proto, const std::string& op, const std::string& name,
                         const std::vector<std::string>& inputs, const std::string& output) {
  auto* node = proto.mutable_graph()->add_node();
  node->set_op_type(op);
  node->set_name(name);
  for (const auto& input : inputs) node->add_input(input);
  node->add_output(output);
  return node;
}

void AddFloatInitializer(onnx::ModelProto& proto, const std::string& name, const std::vector<int64_t>& dims,
                         const std::vector<float>& values) {
  auto* tensor = proto.mutable_graph()->add_initializer();
  tensor->set_name(name);
  tensor->set_data_type(onnx::TensorProto::FLOAT);
  for (int64_t d : dims) tensor->add_dims(d);
  for (float v : values) tensor->add_float_data(v);
}

// [N, 3] -> Dropout(ratio 0.25, an opset-13 input) -> MatMul(W [3, 2]) -> Add(b [2]): one
// Dropout and one Linear whose weight is W transposed to PyTorch's [out, in].
TEST(OnnxImportTest, DropoutAndMatMulAddBecomeDropoutAndLinear) {
  onnx::ModelProto proto = TinyModel({1, 3}, {1, 2});
  AddNode(proto, "Dropout", "/drop/Dropout", {"image", "ratio"}, "d");
  AddNode(proto, "MatMul", "/head/MatMul", {"d", "W"}, "m");
  AddNode(proto, "Add", "/head/Add", {"m", "b"}, "pose");
  AddFloatInitializer(proto, "ratio", {}, {0.25f});
  AddFloatInitializer(proto, "W", {3, 2}, {1, 2, 3, 4, 5, 6});  // W[k][o], row-major
  AddFloatInitializer(proto, "b", {2}, {-1, -2});
  ASSERT_NO_THROW(onnx::checker::check_model(proto));
  const std::string path = TempPath("matmul.onnx");
  SaveProto(proto, path);
  const Model model = ImportOnnx(path);
  ASSERT_EQ(model.spec.layers.size(), 2u);
  EXPECT_EQ(model.spec.layers[0].kind, LayerKind::kDropout);
  EXPECT_EQ(model.spec.layers[0].name, "drop");
  EXPECT_EQ(model.spec.layers[0].dropout_p, 0.25f);
  const LayerSpec& head = model.spec.layers[1];
  EXPECT_EQ(head.kind, LayerKind::kLinear);
  EXPECT_EQ(head.name, "head");
  EXPECT_EQ(head.output, (FeatureShape{2, 1, 1}));
  const Tensor& w = model.layers[1].weight;
  ASSERT_EQ(w.shape(), (Shape{2, 3, 1, 1}));
  const float expected[2][3] = {{1, 3, 5}, {2, 4, 6}};  // weight[o][k] = W[k][o]
  for (int o = 0; o < 2; ++o) {
    for (int k = 0; k < 3; ++k) EXPECT_EQ(w[o * 3 + k], expected[o][k]);
  }
  EXPECT_EQ(model.layers[1].bias[1], -2.0f);
}

// A one-node network Sigmoid(image) -> pose.
TEST(OnnxImportErrorTest, UnsupportedOperatorIsNamed) {
  onnx::ModelProto proto = TinyModel({1, 1, 4, 4}, {1, 1, 4, 4});
  AddNode(proto, "Sigmoid", "/act/Sigmoid", {"image"}, "pose");
  ASSERT_NO_THROW(onnx::checker::check_model(proto));  // a valid model, just not one nanotune runs
  const std::string path = TempPath("sigmoid.onnx");
  SaveProto(proto, path);
  EXPECT_THAT(ImportError(path), AllOf(HasSubstr("unsupported operator"), HasSubstr("Sigmoid"),
                                       HasSubstr("/act/Sigmoid")));
}

TEST(OnnxImportErrorTest, WrongInitializerShapeIsNamed) {
  onnx::ModelProto proto = LoadProto(test_data::SharedModelPath());
  for (auto& tensor : *proto.mutable_graph()->mutable_initializer()) {
    if (tensor.name() != "features.4.weight") continue;
    tensor.set_dims(1, 16);  // [32, 16, 3, 3]: half the input channels features.3 produces
    tensor.mutable_raw_data()->resize(32 * 16 * 3 * 3 * sizeof(float));
  }
  const std::string path = TempPath("wrong_shape.onnx");
  SaveProto(proto, path);
  EXPECT_THAT(ImportError(path), AllOf(HasSubstr("features.4.weight"), HasSubstr("[32, 16, 3, 3]"),
                                       HasSubstr("[32, 32, 3, 3]")));
}

TEST(OnnxImportErrorTest, WrongBatchNormShapeIsNamed) {
  onnx::ModelProto proto = LoadProto(test_data::SharedModelPath());
  for (auto& tensor : *proto.mutable_graph()->mutable_initializer()) {
    if (tensor.name() != "features.11.running_var") continue;
    tensor.set_dims(0, 32);
    tensor.mutable_raw_data()->resize(32 * sizeof(float));
  }
  const std::string path = TempPath("wrong_bn.onnx");
  SaveProto(proto, path);
  EXPECT_THAT(ImportError(path), AllOf(HasSubstr("features.11.running_var"), HasSubstr("[32]"), HasSubstr("[64]")));
}

// The shared model with element `index` of initializer `name` set to `value`.
std::string ModelWithValue(const std::string& name, int index, float value, const std::string& file) {
  onnx::ModelProto proto = LoadProto(test_data::SharedModelPath());
  bool found = false;
  for (auto& tensor : *proto.mutable_graph()->mutable_initializer()) {
    if (tensor.name() != name) continue;
    std::memcpy(tensor.mutable_raw_data()->data() + index * sizeof(float), &value, sizeof(float));
    found = true;
  }
  EXPECT_TRUE(found) << name;
  const std::string path = TempPath(file);
  SaveProto(proto, path);
  return path;
}

TEST(OnnxImportErrorTest, NonFiniteOrAbsurdWeightsAreNamed) {
  const float nan = std::numeric_limits<float>::quiet_NaN();
  const float inf = std::numeric_limits<float>::infinity();
  EXPECT_THAT(ImportError(ModelWithValue("features.0.weight", 5, nan, "nan.onnx")),
              AllOf(HasSubstr("features.0.weight"), HasSubstr("element 5"), HasSubstr("not a finite number")));
  EXPECT_THAT(ImportError(ModelWithValue("fc.bias", 1, -inf, "inf.onnx")),
              AllOf(HasSubstr("fc.bias"), HasSubstr("not a finite number")));
  EXPECT_THAT(ImportError(ModelWithValue("features.4.weight", 0, 1e30f, "huge.onnx")),
              AllOf(HasSubstr("features.4.weight"), HasSubstr("plausible magnitude")));
  EXPECT_THAT(ImportError(ModelWithValue("features.1.running_var", 3, -0.5f, "negvar.onnx")),
              AllOf(HasSubstr("features.1.running_var"), HasSubstr("element 3"), HasSubstr("never negative")));
  EXPECT_THAT(ImportError(ModelWithValue("features.1.running_var", 0, nan, "nanvar.onnx")),
              HasSubstr("features.1.running_var"));
}

TEST(OnnxExportTest, RefusesNonFiniteParametersAndWritesNothing) {
  Model model = RealModel();
  model.layers.back().bias[2] = std::numeric_limits<float>::quiet_NaN();
  const std::string folder = TempPath("nan_export");
  std::filesystem::remove_all(folder);
  std::filesystem::create_directories(folder);
  try {
    ExportOnnx(model, folder + "/model.onnx");
    FAIL() << "a NaN parameter must not be written";
  } catch (const std::runtime_error& e) {
    EXPECT_THAT(e.what(), AllOf(HasSubstr("bias"), HasSubstr("fc"), HasSubstr("element 2")));
  }
  EXPECT_TRUE(std::filesystem::is_empty(folder));  // no model, no temporary file
}

TEST(OnnxExportTest, WritesNoFixedTemporaryNameAndCanRefuseToOverwrite) {
  const std::string folder = TempPath("atomic_export");
  std::filesystem::remove_all(folder);
  std::filesystem::create_directories(folder);
  const std::string path = folder + "/model.onnx";
  { std::ofstream(path + ".tmp") << "a user's own file"; }
  ExportOnnx(RealModel(), path);
  std::ifstream user(path + ".tmp");
  EXPECT_EQ(std::string(std::istreambuf_iterator<char>(user), {}), "a user's own file");
  EXPECT_THROW(ExportOnnx(RealModel(), path, Overwrite::kNo), std::runtime_error);
  EXPECT_NO_THROW(ImportOnnx(path));
  int files = 0;
  for (const auto& entry : std::filesystem::directory_iterator(folder)) files += entry.is_regular_file();
  EXPECT_EQ(files, 2);
}

TEST(OnnxImportErrorTest, NonFloatInitializerIsNamed) {
  onnx::ModelProto proto = LoadProto(test_data::SharedModelPath());
  proto.mutable_graph()->mutable_initializer(0)->set_data_type(onnx::TensorProto::DOUBLE);
  const std::string path = TempPath("double.onnx");
  SaveProto(proto, path);
  EXPECT_THAT(ImportError(path), AllOf(HasSubstr("features.0.weight"), HasSubstr("data type")));
}

TEST(OnnxImportErrorTest, ShortRawDataIsNamed) {
  onnx::ModelProto proto = LoadProto(test_data::SharedModelPath());
  proto.mutable_graph()->mutable_initializer(5)->mutable_raw_data()->resize(100);  // features.4.weight
  const std::string path = TempPath("short_raw.onnx");
  SaveProto(proto, path);
  EXPECT_THAT(ImportError(path), AllOf(HasSubstr("features.4.weight"), HasSubstr("100 bytes"),
                                       HasSubstr("9216 floats")));  // 32 * 32 * 3 * 3
}

TEST(OnnxImportErrorTest, MissingInitializerIsNamed) {
  onnx::ModelProto proto = LoadProto(test_data::SharedModelPath());
  auto* initializers = proto.mutable_graph()->mutable_initializer();
  for (int i = 0; i < initializers->size(); ++i) {
    if (initializers->Get(i).name() == "fc.bias") {
      initializers->DeleteSubrange(i, 1);
      break;
    }
  }
  const std::string path = TempPath("no_bias.onnx");
  SaveProto(proto, path);
  EXPECT_THAT(ImportError(path), AllOf(HasSubstr("fc.bias"), HasSubstr("/fc/Gemm")));
}

TEST(OnnxImportErrorTest, BrokenChainIsReported) {
  onnx::ModelProto proto = LoadProto(test_data::SharedModelPath());
  proto.mutable_graph()->mutable_node(3)->set_input(0, "/features/features.0/Conv_output_0");
  const std::string path = TempPath("branch.onnx");
  SaveProto(proto, path);
  EXPECT_THAT(ImportError(path), AllOf(HasSubstr("sequential"), HasSubstr("/features/features.3/MaxPool")));
}

TEST(OnnxImportErrorTest, UnsupportedConvAttributeIsNamed) {
  onnx::ModelProto proto = LoadProto(test_data::SharedModelPath());
  auto* conv = proto.mutable_graph()->mutable_node(4);
  for (auto& attribute : *conv->mutable_attribute()) {
    if (attribute.name() == "dilations") attribute.set_ints(0, 2);
  }
  const std::string path = TempPath("dilated.onnx");
  SaveProto(proto, path);
  EXPECT_THAT(ImportError(path), AllOf(HasSubstr("/features/features.4/Conv"), HasSubstr("dilations")));
}

// ModelSpecBuilder's own check (kernel larger than its input) surfaces as the import's
// runtime_error, naming the node.
TEST(OnnxImportErrorTest, LayerThatDoesNotFitItsInputIsNamed) {
  onnx::ModelProto proto = LoadProto(test_data::SharedModelPath());
  auto* pool = proto.mutable_graph()->mutable_node(3);
  for (auto& attribute : *pool->mutable_attribute()) {
    if (attribute.name() == "kernel_shape") {
      attribute.set_ints(0, 64);
      attribute.set_ints(1, 64);
    }
  }
  const std::string path = TempPath("huge_pool.onnx");
  SaveProto(proto, path);
  EXPECT_THAT(ImportError(path), AllOf(HasSubstr("/features/features.3/MaxPool"), HasSubstr("kernel")));
}

}  // namespace
}  // namespace nanotune::nn
