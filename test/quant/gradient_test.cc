// The integer backward pass against the float backward pass of the same
// (dequantized) model on simulated frames: the gradients of what each method trains
// agree in direction and size up to the integer path's roundings.
#include <gtest/gtest.h>

#include <cmath>

#include "core/data/frame_tensor.h"
#include "core/nn/network.h"
#include "core/nn/onnx_io.h"
#include "core/sim/simulator.h"
#include "quant/int/int_trainer.h"
#include "quant/int/losses.h"
#include "quant/quantizer.h"

namespace nanotune::quant {
namespace {

struct Agreement {
  double cosine = 0, norm_ratio = 0;
};

Agreement Compare(const std::vector<double>& a, const std::vector<double>& b) {
  double ab = 0, aa = 0, bb = 0;
  for (size_t k = 0; k < a.size(); ++k) {
    ab += a[k] * b[k];
    aa += a[k] * a[k];
    bb += b[k] * b[k];
  }
  if (aa == 0 && bb == 0) return {1, 1};  // both exactly zero (fc.bias when the pulls cancel)
  return {ab / std::sqrt(aa * bb), std::sqrt(aa / bb)};
}

class GradientTest : public ::testing::Test {
 protected:
  static void SetUpTestSuite() {
    sim::FlightSpec spec;
    spec.duration_s = 4.0;
    spec.seed = 5;
    const data::Flight flight = sim::SimulateFlight(spec);
    for (const data::Sample& s : flight.samples) frames_.push_back(s.image);
    float_model_ = nn::ImportOnnx(std::string(NANOTUNE_SOURCE_DIR) + "/models/frontnet_sim.onnx");
    int_model_ = Quantize(float_model_, frames_);
  }

  // Gradients of both paths for dL/dpredictions = sign pattern / (4 N), the same for
  // every frame, or with `opposite_neighbours` negated on every odd frame (a state-
  // consistency pair's two ends pull opposite ways).
  void Run(nn::FineTuneMode mode, bool opposite_neighbours = false) {
    const int n = static_cast<int>(frames_.size());
    IntModel q = int_model_;
    IntTrainer trainer(&q, float_model_.spec, {.mode = mode, .dropout = false, .threads = 2});
    trainer.Forward(FramesToBytes(frames_), n, 0);
    const int64_t w_q30 = (int64_t{1} << 30) / (4 * n);
    std::vector<int64_t> grad(4 * n);
    nn::Tensor float_grad(nn::Shape{n, 4, 1, 1});
    for (int k = 0; k < 4 * n; ++k) {
      int sign = (k % 4 == 0 || k % 4 == 3) ? 1 : -1;
      if (opposite_neighbours && (k / 4) % 2 == 1) sign = -sign;
      grad[k] = sign * (w_q30 << 10);
      float_grad[k] = static_cast<float>(std::ldexp(static_cast<double>(grad[k]), kLossGradientExponent));
    }
    trainer.Backward(grad, kLossGradientExponent);
    int_trained_ = trainer.trained();

    nn::Network network(Dequantize(int_model_, float_model_.spec));
    network.ConfigureTraining({.mode = mode, .dropout = false});
    nn::Tensor images;
    data::FramesToTensor(frames_, &images);
    network.TrainingForward(images, 0);
    network.Backward(float_grad);
    float_grads_.clear();
    for (const nn::TrainedParameter& p : network.TrainedParameters()) {
      float_grads_[p.name] = std::vector<double>(p.grad->data(), p.grad->data() + p.grad->size());
    }
  }

  // The integer gradient of `t` in the float parameter's units (docs/quant.md).
  std::vector<double> InFloatUnits(const TrainedTensor& t) const {
    const Stage& s = int_model_.stages[t.stage];
    std::vector<double> out(t.gradient.size());
    for (size_t k = 0; k < out.size(); ++k) {
      const int c = static_cast<int>(k / (t.role == TensorRole::kWeight ? s.taps() : 1));
      const double g = std::ldexp(static_cast<double>(t.gradient[k]), t.gradient_exp);
      const double sigma = std::ldexp(static_cast<double>(s.weight_scale[c]), -s.weight_scale_shift);
      const double m = std::ldexp(static_cast<double>(s.multiplier[c]), -s.scale_shift);
      switch (t.role) {
        case TensorRole::kOffset: out[k] = std::ldexp(g, -s.offset_exp); break;
        case TensorRole::kMultiplier: out[k] = std::ldexp(g, s.scale_shift) * sigma; break;
        case TensorRole::kWeight:  // dL/dq_w over the float weight per q_w step
          out[k] = std::ldexp(g, kWeightMasterFractionBits) / (s.bn_layer >= 0 ? sigma : m);
          break;
      }
    }
    return out;
  }

  std::string FloatName(const TrainedTensor& t) const {
    const Stage& s = int_model_.stages[t.stage];
    const int layer = t.role == TensorRole::kWeight ? s.spec_layer : (s.bn_layer >= 0 ? s.bn_layer : s.spec_layer);
    return float_model_.spec.layers[layer].name + (t.role == TensorRole::kOffset ? ".bias" : ".weight");
  }

  void ExpectAgreement(double min_cosine, double ratio_tolerance) {
    ASSERT_FALSE(int_trained_.empty());
    for (const TrainedTensor& t : int_trained_) {
      const std::string name = FloatName(t);
      ASSERT_TRUE(float_grads_.count(name)) << name;
      const Agreement a = Compare(InFloatUnits(t), float_grads_[name]);
      EXPECT_GT(a.cosine, min_cosine) << name;
      EXPECT_NEAR(a.norm_ratio, 1.0, ratio_tolerance) << name;
    }
  }

  static std::vector<cv::Mat> frames_;
  static nn::Model float_model_;
  static IntModel int_model_;
  std::vector<TrainedTensor> int_trained_;
  std::map<std::string, std::vector<double>> float_grads_;
};

std::vector<cv::Mat> GradientTest::frames_;
nn::Model GradientTest::float_model_;
IntModel GradientTest::int_model_;

TEST_F(GradientTest, BatchNormScalesAndOffsets) {
  Run(nn::FineTuneMode::kBatchNormOnly);
  // The bounds are the agreement measured on the first sim model (cosine >= 0.990,
  // ratio within a few percent); what is left is the int16 error and uint8 activation
  // rounding. Measured on the current one (calibration clip 0.8, quant/quantizer.h):
  // worst cosine 0.9955 (features.1, the first block's scale, whose gradient crosses
  // every requantization), norm ratios 0.988-1.050 (1.050: features.1.bias); portable
  // within 0.001 of that (the float calibration differs in its last bits per level, so
  // the integer model does). Before the backward masked the error with relu_pass
  // (kernels.h, RequantizeConv) it stopped where a positive value rounds to 0, and
  // features.1 measured 0.9737 and 1.12: its channel 3, whose offset (27 steps) is
  // above its largest output (22), weighs each such value by that offset.
  ExpectAgreement(0.99, 0.07);
}

TEST_F(GradientTest, LastLayer) {
  Run(nn::FineTuneMode::kLastLayerOnly);
  ExpectAgreement(0.999, 0.01);  // measured: 0.99995, 1.002
}

TEST_F(GradientTest, AllWeights) {
  Run(nn::FineTuneMode::kAll);
  // The bounds of BatchNormScalesAndOffsets, for the same reason. Measured: worst cosine
  // 0.9947 (features.4.weight), norm ratios 0.998-1.052 (1.052: features.0.weight); 0.974
  // and 1.12 before relu_pass. features.0 reads the images the trainer must keep: this
  // test caught it reading the caller's freed buffer.
  ExpectAgreement(0.99, 0.07);
}

// The tests above give every frame the same output gradient, so a backward that mixed up
// frames would pass them. Here neighbouring frames (0.25 s apart) pull opposite ways,
// and the weight gradients are small differences of nearly equal terms. Measured: worst
// cosine 0.944 (features.20.weight), norm ratios 0.935-1.117; those are the same to four
// decimals with the error rows rounded to 12 bits instead of 16, so what is left is the
// two frames' uint8 activations, whose rounding the cancellation magnifies (with the
// batch's halves opposite instead, the worst cosine is 0.983). A mixed-up frame drives
// the cosine towards 0.
TEST_F(GradientTest, AllWeightsWithNeighboursPullingOppositeWays) {
  Run(nn::FineTuneMode::kAll, /*opposite_neighbours=*/true);
  ExpectAgreement(0.9, 0.2);
}

}  // namespace
}  // namespace nanotune::quant
