// Parameter, stored-activation and MAC counts, checked against arithmetic done here
// from the layer table in docs/DESIGN.md (not from the library's own formulas).
#include "gapmodel/step_cost.h"

#include <cmath>
#include <cstdio>
#include <string>

#include <gtest/gtest.h>

#include "core/nn/model_spec.h"
#include "core/nn/finetune_mode.h"

namespace nanotune::gapmodel {
namespace {

using nn::FineTuneMode;

// The eight convolutions of PULP-Frontnet 160x32, from the DESIGN.md table.
struct Conv {
  int64_t cin, cout, k, hin, win, hout, wout;
  int64_t Forward() const { return hout * wout * cout * cin * k * k; }
  int64_t InputGradFullGrid() const { return hin * win * cin * cout * k * k; }
  int64_t OutputElements() const { return cout * hout * wout; }
  int64_t InputElements() const { return cin * hin * win; }
};
const Conv kConvs[7] = {
    {1, 32, 5, 96, 160, 48, 80},  // stem conv, 5/2/2
    {32, 32, 3, 24, 40, 12, 20},  // layer1.conv1, 3/2/1 (after the 2x2 max-pool)
    {32, 32, 3, 12, 20, 12, 20},  // layer1.conv2
    {32, 64, 3, 12, 20, 6, 10},   // layer2.conv1
    {64, 64, 3, 6, 10, 6, 10},    // layer2.conv2
    {64, 128, 3, 6, 10, 3, 5},    // layer3.conv1
    {128, 128, 3, 3, 5, 3, 5},    // layer3.conv2
};
constexpr int64_t kFcIn = 1920, kFcOut = 4;

struct Sums {
  int64_t conv_forward = 0, conv_input_grad_except_first = 0, conv_forward_except_first = 0;
  int64_t bn_elements = 0, bn_elements_except_first = 0, conv_inputs = 0;
};
Sums FrontnetSums() {
  Sums s;
  for (int i = 0; i < 7; ++i) {
    s.conv_forward += kConvs[i].Forward();
    s.bn_elements += kConvs[i].OutputElements();
    s.conv_inputs += kConvs[i].InputElements();
    if (i > 0) {
      s.conv_input_grad_except_first += kConvs[i].InputGradFullGrid();
      s.conv_forward_except_first += kConvs[i].Forward();
      s.bn_elements_except_first += kConvs[i].OutputElements();
    }
  }
  return s;
}

std::string OneDecimal(double value) {
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, "%.1f", value);
  return buffer;
}

TEST(StepCostTest, FrontnetSumsMatchDesignNotes) {
  const Sums s = FrontnetSums();
  EXPECT_EQ(s.conv_forward + kFcIn * kFcOut, 14'138'880);  // DESIGN.md: forward MACs
  EXPECT_EQ(nn::FrontnetSpec().ForwardMacs(), 14'138'880);
}

TEST(StepCostTest, TrainableParametersPerMethod) {
  const nn::ModelSpec spec = nn::FrontnetSpec();
  int64_t conv_weights = 0, bn_channels = 0;
  for (const Conv& c : kConvs) {
    conv_weights += c.cout * c.cin * c.k * c.k;
    bn_channels += c.cout;
  }
  EXPECT_EQ(conv_weights, 295'712);
  const int64_t fc = kFcIn * kFcOut + kFcOut;
  EXPECT_EQ(ComputeStepCost(spec, FineTuneMode::kAll).trainable_params, conv_weights + 2 * bn_channels + fc);
  EXPECT_EQ(ComputeStepCost(spec, FineTuneMode::kAll).trainable_params, 304'356);
  EXPECT_EQ(ComputeStepCost(spec, FineTuneMode::kBatchNormOnly).trainable_params, 2 * bn_channels);
  EXPECT_EQ(ComputeStepCost(spec, FineTuneMode::kLastLayerOnly).trainable_params, fc);
  EXPECT_EQ(ComputeStepCost(spec, FineTuneMode::kBiasOnly).trainable_params, bn_channels + kFcOut);
  EXPECT_EQ(ComputeStepCost(spec, FineTuneMode::kBiasAndLastLayer).trainable_params, bn_channels + fc);
  // Table II, in thousands to one decimal.
  EXPECT_EQ(OneDecimal(ComputeStepCost(spec, FineTuneMode::kAll).trainable_params / 1e3), "304.4");
  EXPECT_EQ(OneDecimal(ComputeStepCost(spec, FineTuneMode::kBatchNormOnly).trainable_params / 1e3), "1.0");
  EXPECT_EQ(OneDecimal(ComputeStepCost(spec, FineTuneMode::kLastLayerOnly).trainable_params / 1e3), "7.7");
  EXPECT_EQ(OneDecimal(ComputeStepCost(spec, FineTuneMode::kBiasOnly).trainable_params / 1e3), "0.5");
}

TEST(StepCostTest, PaperCountingReproducesTableTwoMacs) {
  const nn::ModelSpec spec = nn::FrontnetSpec();
  const Sums s = FrontnetSums();
  const int64_t fc = kFcIn * kFcOut;
  const int64_t forward = s.conv_forward + fc + s.bn_elements;  // BN forward: 1 MAC per element
  // all: + conv weight grads (= forward) + fc weight and input grad + conv input
  // grads over the input grid (not the first conv) + BN input grad everywhere (the
  // stem conv trains, so the backward pass crosses the first BN) + BN gamma grads.
  const int64_t all = forward + s.conv_forward + 2 * fc + s.conv_input_grad_except_first + 2 * s.bn_elements;
  // bn: no conv or fc weight grads; the backward pass stops at the first BN.
  const int64_t bn = forward + fc + s.conv_input_grad_except_first + s.bn_elements_except_first + s.bn_elements;
  const int64_t fc_only = forward + fc;
  const int64_t bias = forward + fc + s.conv_input_grad_except_first + s.bn_elements_except_first;
  EXPECT_EQ(all, 53'064'960);
  EXPECT_EQ(ComputeStepCost(spec, FineTuneMode::kAll).macs.Total(Counting::kPaper), all);
  EXPECT_EQ(ComputeStepCost(spec, FineTuneMode::kBatchNormOnly).macs.Total(Counting::kPaper), bn);
  EXPECT_EQ(ComputeStepCost(spec, FineTuneMode::kLastLayerOnly).macs.Total(Counting::kPaper), fc_only);
  EXPECT_EQ(ComputeStepCost(spec, FineTuneMode::kBiasOnly).macs.Total(Counting::kPaper), bias);
  EXPECT_EQ(OneDecimal(all * 1e-6), "53.1");
  EXPECT_EQ(OneDecimal(bn * 1e-6), "38.8");
  EXPECT_EQ(OneDecimal(fc_only * 1e-6), "14.3");
  EXPECT_EQ(OneDecimal(bias * 1e-6), "38.7");
}

TEST(StepCostTest, TightCountingUsesTheOutputGrid) {
  const nn::ModelSpec spec = nn::FrontnetSpec();
  const Sums s = FrontnetSums();
  for (FineTuneMode mode : nn::AllFineTuneModes()) {
    const MacCounts m = ComputeStepCost(spec, mode).macs;
    const bool crosses_convs = mode != FineTuneMode::kLastLayerOnly;
    EXPECT_EQ(m.Total(Counting::kPaper) - m.Total(Counting::kTight),
              crosses_convs ? s.conv_input_grad_except_first - s.conv_forward_except_first : 0)
        << nn::ToString(mode);
  }
  EXPECT_EQ(ComputeStepCost(spec, FineTuneMode::kAll).macs.Total(Counting::kTight), 39'793'920);
}

TEST(StepCostTest, StrideTwoInputGradientIsFourTimesForward) {
  const nn::ModelSpec spec = nn::FrontnetSpec();
  const StepCost cost = ComputeStepCost(spec, FineTuneMode::kAll);
  const LayerCost& stem = cost.layers[spec.IndexOf("features.0")];
  EXPECT_EQ(stem.macs.input_grad, 0);  // nothing in front of the first conv
  const LayerCost& l1c1 = cost.layers[spec.IndexOf("features.4")];
  EXPECT_EQ(l1c1.macs.input_grad, 4 * l1c1.macs.forward);
  EXPECT_EQ(l1c1.macs.input_grad_tight, l1c1.macs.forward);
  const LayerCost& l1c2 = cost.layers[spec.IndexOf("features.7")];
  EXPECT_EQ(l1c2.macs.input_grad, l1c2.macs.forward);  // stride 1, same grid
}

TEST(StepCostTest, StoredActivationsReproduceTableTwo) {
  const nn::ModelSpec spec = nn::FrontnetSpec();
  const Sums s = FrontnetSums();
  const StepCost all = ComputeStepCost(spec, FineTuneMode::kAll);
  const StepCost bn = ComputeStepCost(spec, FineTuneMode::kBatchNormOnly);
  const StepCost fc = ComputeStepCost(spec, FineTuneMode::kLastLayerOnly);
  // all: every conv input, the fc input and every BN x-hat; no masks (recomputable).
  EXPECT_EQ(all.stored.elements, s.conv_inputs + kFcIn + s.bn_elements);
  EXPECT_EQ(all.stored.mask_bits, 0);
  EXPECT_EQ(bn.stored.elements, s.bn_elements);
  EXPECT_EQ(bn.stored.mask_bits, 0);
  EXPECT_EQ(fc.stored.elements, kFcIn);
  EXPECT_EQ(fc.stored.mask_bits, 0);
  EXPECT_DOUBLE_EQ(all.stored.Bytes(Precision::kInt8) / 1024.0, 217.5);
  EXPECT_DOUBLE_EQ(bn.stored.Bytes(Precision::kInt8) / 1024.0, 146.25);
  EXPECT_EQ(OneDecimal(bn.stored.Bytes(Precision::kInt8) / 1024.0), "146.2");
  EXPECT_EQ(OneDecimal(fc.stored.Bytes(Precision::kInt8) / 1024.0), "1.9");
  EXPECT_EQ(all.stored.Bytes(Precision::kFp32), 4 * all.stored.elements);
  EXPECT_EQ(all.stored.Bytes(Precision::kFp16), 2 * all.stored.elements);
}

TEST(StepCostTest, BiasOnlyStoresMasksNotValues) {
  const nn::ModelSpec spec = nn::FrontnetSpec();
  const Sums s = FrontnetSums();
  const StepCost bias = ComputeStepCost(spec, FineTuneMode::kBiasOnly);
  EXPECT_EQ(bias.stored.elements, 0);
  // One bit per element of each of the seven ReLUs (all behind the first trained
  // layer, BN 1), and a 2-bit argmax per output of the 2x2 max-pool (32x24x40).
  const int64_t pool_outputs = 32 * 24 * 40;
  EXPECT_EQ(bias.stored.mask_bits, s.bn_elements + 2 * pool_outputs);
  EXPECT_EQ(bias.stored.MaskBytes(), (s.bn_elements + 2 * pool_outputs) / 8);
  // Masks do not depend on the value precision.
  EXPECT_EQ(bias.stored.Bytes(Precision::kFp32), bias.stored.Bytes(Precision::kInt8));
}

// A network that is not Frontnet, counted by hand:
//   input 2x8x8 -> conv 4, k3 s1 p1 -> 4x8x8 -> BN -> ReLU -> maxpool 2 -> 4x4x4
//   -> conv 8, k3 s2 p1, bias -> 8x2x2 -> ReLU -> flatten 32 -> linear 3, bias.
nn::ModelSpec ToySpec() {
  return nn::ModelSpecBuilder("toy", {2, 8, 8})
      .Conv2d("c1", 4, 3, 1, 1, false)
      .BatchNorm2d("bn1")
      .ReLU("r1")
      .MaxPool2d("pool", 2, 2)
      .Conv2d("c2", 8, 3, 2, 1, true)
      .ReLU("r2")
      .Flatten("flat")
      .Linear("fc", 3, true)
      .Build();
}

TEST(StepCostTest, ToyNetworkAllMethod) {
  const StepCost cost = ComputeStepCost(ToySpec(), FineTuneMode::kAll);
  const int64_t c1_fwd = 4 * 8 * 8 * 2 * 9;  // 4,608
  const int64_t c2_fwd = 8 * 2 * 2 * 4 * 9;  // 1,152
  const int64_t fc = 32 * 3;
  const int64_t bn = 4 * 8 * 8;
  EXPECT_EQ(cost.trainable_params, 4 * 2 * 9 + 2 * 4 + 8 * 4 * 9 + 8 + fc + 3);
  EXPECT_EQ(cost.macs.forward, c1_fwd + c2_fwd + fc);
  EXPECT_EQ(cost.macs.bn_forward, bn);
  EXPECT_EQ(cost.macs.input_grad, 4 * 4 * 4 * 8 * 9 + fc);  // c2 over its 4x4x4 input grid, fc
  EXPECT_EQ(cost.macs.input_grad_tight, c2_fwd + fc);
  EXPECT_EQ(cost.macs.weight_grad, c1_fwd + c2_fwd + fc);
  EXPECT_EQ(cost.macs.bn_input_grad, bn);
  EXPECT_EQ(cost.macs.bn_weight_grad, bn);
  // Stored: c1 input 128, bn1 x-hat 256, c2 input 64, fc input 32. No masks: r1 and
  // the pool are recomputed from x-hat, r2's output is the kept fc input reshaped.
  EXPECT_EQ(cost.stored.elements, 128 + 256 + 64 + 32);
  EXPECT_EQ(cost.stored.mask_bits, 0);
}

TEST(StepCostTest, ToyNetworkBiasOnlyStoresEveryMask) {
  const StepCost cost = ComputeStepCost(ToySpec(), FineTuneMode::kBiasOnly);
  // Trained: bn1 beta, c2 bias, fc bias: 4 + 8 + 3.
  EXPECT_EQ(cost.trainable_params, 15);
  EXPECT_EQ(cost.stored.elements, 0);
  // r1: 4x8x8 bits; pool: 4x4x4 outputs x 2 bits; r2: 8x2x2 bits.
  EXPECT_EQ(cost.stored.mask_bits, 256 + 128 + 32);
  EXPECT_EQ(cost.stored.MaskBytes(), 52);
  // The backward pass crosses c2 and fc but not c1 or bn1 (bn1 is the first trained).
  EXPECT_EQ(cost.macs.input_grad, 4 * 4 * 4 * 8 * 9 + 32 * 3);
  EXPECT_EQ(cost.macs.bn_input_grad, 0);
  EXPECT_EQ(cost.macs.weight_grad, 0);
}

TEST(StepCostTest, ToyNetworkLastLayerOnlyHasNoBackwardBeyondFc) {
  const StepCost cost = ComputeStepCost(ToySpec(), FineTuneMode::kLastLayerOnly);
  EXPECT_EQ(cost.macs.input_grad, 0);
  EXPECT_EQ(cost.macs.bn_input_grad, 0);
  EXPECT_EQ(cost.macs.weight_grad, 32 * 3);
  EXPECT_EQ(cost.stored.elements, 32);
  EXPECT_EQ(cost.stored.mask_bits, 0);
  for (const LayerCost& layer : cost.layers) EXPECT_FALSE(layer.backward_crosses) << layer.name;
}

TEST(StepCostTest, ParsePrecision) {
  EXPECT_EQ(ParsePrecision("fp16"), Precision::kFp16);
  EXPECT_EQ(BytesPerValue(ParsePrecision("int8")), 1);
  try {
    ParsePrecision("fp64");
    FAIL() << "no exception";
  } catch (const std::invalid_argument& e) {
    EXPECT_NE(std::string(e.what()).find("fp64"), std::string::npos);
  }
}

}  // namespace
}  // namespace nanotune::gapmodel
