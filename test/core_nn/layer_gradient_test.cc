// Every float layer against the double-precision reference: forward values, and
// input and parameter gradients against central finite differences.
#include <gtest/gtest.h>

#include "core/nn/internal/batch_norm.h"
#include "core/nn/network.h"
#include "core/nn/internal/packed_bits.h"
#include "core/nn/internal/simple_layers.h"
#include "test/core_nn/test_util.h"

namespace nanotune::nn {
namespace {

using test_ref::DTensor;

struct LayerCase {
  std::string label;
  ModelSpec spec;  // one layer (the last of the spec is checked)
  BatchNormMode bn = BatchNormMode::kRunningStatistics;
  bool fused_relu = false;
  bool dropout = false;
  bool fused_pool = false;  // batch norm only, with fused_relu: a 2x2 / stride-2 max-pool after the ReLU
};
// gtest prints a parameter into ctest's test name: the label, not the struct's bytes
// (which hold pointers and so change from build to build).
void PrintTo(const LayerCase& c, std::ostream* os) { *os << c.label; }

class LayerGradientTest : public ::testing::TestWithParam<LayerCase> {};

void CheckLayer(const LayerCase& test_case) {
  const LayerSpec& spec = test_case.spec.layers.back();
  const int batch = 3;
  Model model = test_ref::RandomModel(test_case.spec, 11);
  LayerParameters& params = model.layers.back();
  std::unique_ptr<Layer> layer = MakeLayer(spec, spec.HasParameters() || spec.kind == LayerKind::kBatchNorm2d ? &params : nullptr);
  const LayerSpec pool = test_case.fused_pool
                             ? ModelSpecBuilder("pool", spec.output).MaxPool2d("p", 2, 2).Build().layers.back()
                             : LayerSpec{};
  if (spec.kind == LayerKind::kBatchNorm2d) {
    auto* bn = static_cast<BatchNorm2d*>(layer.get());
    bn->set_fused_relu(test_case.fused_relu);
    if (test_case.fused_pool) bn->set_fused_max_pool(pool);
    bn->set_training_mode(test_case.bn);
  }
  layer->set_backward_needs({.input_grad = true, .weight_grad = spec.WeightCount() > 0,
                             .bias_grad = spec.BiasCount() > 0});
  const Tensor x = test_ref::RandomTensor(Shape{batch, spec.input.c, spec.input.h, spec.input.w}, 5);
  BatchActivation x_cm, y_cm, dy_cm, dx_cm;
  ToChannelMajor(x, &x_cm);
  LayerContext ctx{.threads = 2, .training = true, .batch_norm = test_case.bn, .dropout = test_case.dropout,
                   .dropout_seed = 9, .step = 3};
  // Forward in training mode updates running statistics; the reference uses the
  // statistics from before.
  const std::vector<test_ref::DLayer> before = test_ref::ToDouble(model);
  layer->Forward(x_cm, &y_cm, ctx);
  const Tensor y = FromChannelMajor(y_cm);

  const bool batch_stats = test_case.bn == BatchNormMode::kBatchStatistics;
  std::vector<bool> keep;
  if (test_case.dropout) {
    for (int64_t i = 0; i < y.size(); ++i) keep.push_back(y[i] != 0.0f);  // x has no zeros
  }
  std::vector<test_ref::DLayer> p = before;
  DTensor dx_ref = test_ref::ToDTensor(x);
  auto reference = [&](const DTensor& in) {
    DTensor out = test_ref::LayerForward(spec, p.back(), in, batch_stats, test_case.dropout ? &keep : nullptr);
    if (test_case.fused_relu) {
      for (auto& v : out.v) v = std::max(0.0, v);
    }
    if (test_case.fused_pool) out = test_ref::LayerForward(pool, test_ref::DLayer{}, out, false, nullptr);
    return out;
  };
  const DTensor y_ref = reference(dx_ref);
  ASSERT_EQ(y_ref.v.size(), static_cast<size_t>(y.size()));
  for (int64_t i = 0; i < y.size(); ++i) {
    ASSERT_NEAR(y[i], y_ref.v[i], 1e-5 * std::max(1.0, std::abs(y_ref.v[i]))) << "output " << i;
  }

  const std::vector<double> r = test_ref::RandomVector(y.size(), 21);
  ToChannelMajor(test_ref::ToFloatTensor(r, y.shape()), &dy_cm);
  layer->Backward(x_cm, dy_cm, &dx_cm, ctx);
  const Tensor dx = FromChannelMajor(dx_cm);
  const double h = 1e-6;
  auto loss = [&]() { return test_ref::Dot(reference(dx_ref), r); };
  for (int64_t i = 0; i < x.size(); ++i) {
    const double fd = test_ref::CentralDifference(&dx_ref.v[i], h, loss);
    EXPECT_NEAR(dx[i], fd, test_ref::GradientTolerance(fd)) << test_case.label << " dx[" << i << "]";
  }
  if (spec.WeightCount() > 0) {
    for (size_t i = 0; i < p.back().weight.size(); ++i) {
      const double fd = test_ref::CentralDifference(&p.back().weight[i], h, loss);
      EXPECT_NEAR(layer->weight_grad()[i], fd, test_ref::GradientTolerance(fd)) << test_case.label << " dW[" << i << "]";
    }
  }
  if (spec.BiasCount() > 0) {
    for (size_t i = 0; i < p.back().bias.size(); ++i) {
      const double fd = test_ref::CentralDifference(&p.back().bias[i], h, loss);
      EXPECT_NEAR(layer->bias_grad()[i], fd, test_ref::GradientTolerance(fd)) << test_case.label << " db[" << i << "]";
    }
  }
}

// Every layer at every CPU level this machine has (the kernels come from its table).
TEST_P(LayerGradientTest, ForwardAndGradientsMatchDoubleReference) {
  for (Isa isa : test_ref::AvailableIsas()) {
    SCOPED_TRACE(IsaName(isa));
    test_ref::ScopedIsa level(isa);
    CheckLayer(GetParam());
    if (HasFatalFailure()) return;
  }
}

ModelSpecBuilder Input(FeatureShape shape) { return ModelSpecBuilder("layer", shape); }

std::vector<LayerCase> LayerCases() {
  std::vector<LayerCase> cases;
  cases.push_back({"conv3x3_s2_p1_bias", Input({3, 7, 9}).Conv2d("c", 4, 3, 2, 1, true).Build()});
  cases.push_back({"conv3x3_s1_p1", Input({4, 5, 6}).Conv2d("c", 3, 3, 1, 1, false).Build()});
  cases.push_back({"conv5x5_s2_p2_cin1", Input({1, 10, 12}).Conv2d("c", 5, 5, 2, 2, false).Build()});
  // Rows of 35 and 22 outputs: the 16-wide stride-2 gather/scatter plus remainders.
  cases.push_back({"conv3x3_s2_p1_wide", Input({2, 5, 70}).Conv2d("c", 3, 3, 2, 1, false).Build()});
  cases.push_back({"conv5x5_s2_p2_wide", Input({1, 6, 44}).Conv2d("c", 4, 5, 2, 2, false).Build()});
  // Kernel rows of whole 16-tap vectors: the direct weight gradient (conv2d.cc), with
  // output channels that leave its last tile of channels partial.
  cases.push_back({"conv3x3_s1_p1_cin16", Input({16, 5, 6}).Conv2d("c", 13, 3, 1, 1, false).Build()});
  cases.push_back({"conv3x3_s2_p1_cin32_bias", Input({32, 7, 9}).Conv2d("c", 10, 3, 2, 1, true).Build()});
  // Maps one pixel high or wide: stride 2's input gradient has parity classes with no pixels.
  cases.push_back({"conv3x3_s2_p1_one_row", Input({2, 1, 6}).Conv2d("c", 3, 3, 2, 1, false).Build()});
  cases.push_back({"conv3x3_s2_p1_one_column", Input({2, 5, 1}).Conv2d("c", 3, 3, 2, 1, false).Build()});
  // Strided input gradients on the direct tiles, one piece per phase pair: a kernel
  // that fits the stride (odd maps leave the last row and column to taps past dy's
  // edge), stride 3, and a kernel smaller than the stride (inputs no tap reaches).
  cases.push_back({"conv2x2_s2_p0_odd", Input({3, 7, 9}).Conv2d("c", 5, 2, 2, 0, false).Build()});
  cases.push_back({"conv3x3_s3_p1", Input({2, 8, 10}).Conv2d("c", 4, 3, 3, 1, false).Build()});
  cases.push_back({"conv1x1_s2_p0", Input({3, 5, 7}).Conv2d("c", 2, 1, 2, 0, true).Build()});
  // One input channel and output rows of whole vectors: the pixel-lane weight gradient
  // (even and odd input widths, a channel count no tile size divides).
  cases.push_back({"conv5x5_s2_p2_cin1_rows_of_16", Input({1, 5, 32}).Conv2d("c", 6, 5, 2, 2, false).Build()});
  cases.push_back({"conv3x3_s2_p1_cin1_odd_width", Input({1, 5, 63}).Conv2d("c", 5, 3, 2, 1, true).Build()});
  cases.push_back({"conv1x1_s1_p0", Input({6, 3, 4}).Conv2d("c", 2, 1, 1, 0, true).Build()});
  cases.push_back({"bn_running", Input({3, 4, 5}).BatchNorm2d("bn").Build()});
  cases.push_back({"bn_batch", Input({3, 4, 5}).BatchNorm2d("bn").Build(), BatchNormMode::kBatchStatistics});
  cases.push_back({"bn_relu_running", Input({3, 4, 5}).BatchNorm2d("bn").Build(),
                   BatchNormMode::kRunningStatistics, true});
  cases.push_back({"bn_relu_batch", Input({3, 4, 5}).BatchNorm2d("bn").Build(),
                   BatchNormMode::kBatchStatistics, true});
  // Batch norm, ReLU and max-pool as one layer (features.1-.3), on rows of 18 windows:
  // the 16-wide vector path plus a padded remainder.
  cases.push_back({"bn_relu_pool_running", Input({3, 4, 36}).BatchNorm2d("bn").Build(),
                   BatchNormMode::kRunningStatistics, true, false, true});
  cases.push_back({"bn_relu_pool_batch", Input({3, 4, 36}).BatchNorm2d("bn").Build(),
                   BatchNormMode::kBatchStatistics, true, false, true});
  cases.push_back({"relu", Input({3, 4, 5}).ReLU("r").Build()});
  cases.push_back({"maxpool2_s2", Input({2, 6, 8}).MaxPool2d("p", 2, 2).Build()});
  // Rows of 20 outputs: the 16-wide vector path plus a scalar remainder.
  cases.push_back({"maxpool2_s2_wide", Input({2, 6, 40}).MaxPool2d("p", 2, 2).Build()});
  cases.push_back({"maxpool3_s2_overlap", Input({2, 7, 9}).MaxPool2d("p", 3, 2).Build()});
  cases.push_back({"maxpool2_s2_odd", Input({2, 7, 9}).MaxPool2d("p", 2, 2).Build()});
  cases.push_back({"flatten", Input({3, 2, 4}).Flatten("f").Build()});
  cases.push_back({"dropout", Input({40, 1, 1}).Dropout("d", 0.5f).Build(), BatchNormMode::kRunningStatistics,
                   false, true});
  cases.push_back({"linear", Input({12, 1, 1}).Linear("fc", 4, true).Build()});
  return cases;
}

INSTANTIATE_TEST_SUITE_P(AllLayers, LayerGradientTest, ::testing::ValuesIn(LayerCases()),
                         [](const auto& info) { return info.param.label; });

}  // namespace
}  // namespace nanotune::nn

namespace nanotune::nn {
namespace {

TEST(PackedBitsTest, ManyCodesAtOnceRoundTripAcrossWordBoundaries) {
  PackedBits bits;
  bits.Resize(1, 100, 2);
  PackedBits::Writer writer(bits.row(0), 2);
  // 3 single codes, then 16-code blocks that straddle the 64-bit words.
  uint64_t expected[100];
  for (int i = 0; i < 100; ++i) expected[i] = (i * 7 + 3) % 4;
  int i = 0;
  for (; i < 3; ++i) writer.Put(expected[i]);
  for (; i + 16 <= 99; i += 16) {
    uint64_t codes = 0;
    for (int k = 0; k < 16; ++k) codes |= expected[i + k] << (2 * k);
    writer.PutMany(codes, 16);
  }
  for (; i < 100; ++i) writer.Put(expected[i]);
  writer.Flush();
  for (int k = 0; k < 100; ++k) ASSERT_EQ(PackedBits::Get(bits.row(0), k, 2), expected[k]) << k;
  PackedBits::Reader reader(bits.row(0), 2);
  for (int k = 0; k < 3; ++k) EXPECT_EQ(reader.Next(), expected[k]);
  const uint64_t block = reader.NextMany(16);
  for (int k = 0; k < 16; ++k) EXPECT_EQ((block >> (2 * k)) & 3, expected[3 + k]) << k;
  EXPECT_EQ(reader.Next(), expected[19]);
}

}  // namespace
}  // namespace nanotune::nn
