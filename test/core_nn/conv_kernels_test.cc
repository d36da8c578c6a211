// The direct convolution kernels (ConvForward's and Predict's fast path) against
// the double-precision reference layers, on shapes that exercise every tiling
// path: all kernel sizes, strides and paddings, channel counts that are not
// multiples of 16, output-channel groups of 1, 2 and 4 vectors, tiles that cross
// rows and samples, and the fused 2x2 max-pool; at every CPU level this machine has.
#include <gtest/gtest.h>

#include <cmath>
#include <cstring>
#include <string>

#include "core/nn/internal/conv2d.h"
#include "core/nn/internal/conv_kernels.h"
#include "core/nn/network.h"
#include "test/core_nn/test_util.h"

namespace nanotune::nn {
namespace {

using test_ref::DTensor;

struct ConvCase {
  FeatureShape input;
  int cout, kernel, stride, padding;
  bool bias;
  int batch;

  LayerSpec Spec() const {
    return ModelSpecBuilder("conv", input).Conv2d("c", cout, kernel, stride, padding, bias).Build().layers[0];
  }
  std::string Label() const {
    return input.ToString() + "->" + std::to_string(cout) + " k" + std::to_string(kernel) + " s" +
           std::to_string(stride) + " p" + std::to_string(padding) + (bias ? " bias" : "") + " batch " +
           std::to_string(batch);
  }
};

// Kernel sizes 1..5 x strides 1..3 x paddings 0..2, cycling through channel
// counts (group widths 16, 32 and 64, with partial groups) and batch sizes.
std::vector<ConvCase> ConvCases() {
  struct Channels {
    int cin, cout;
  };
  const Channels channels[] = {{1, 5}, {3, 17}, {17, 33}, {5, 64}, {20, 70}, {2, 128}, {9, 16}};
  std::vector<ConvCase> cases;
  int index = 0;
  for (int kernel = 1; kernel <= 5; ++kernel) {
    for (int stride = 1; stride <= 3; ++stride) {
      for (int padding = 0; padding <= 2; ++padding) {
        const Channels c = channels[index % 7];
        cases.push_back({{c.cin, 9 + index % 4, 11 + index % 3}, c.cout, kernel, stride, padding,
                         index % 2 == 0, index % 3 == 0 ? 3 : 1});
        ++index;
      }
    }
  }
  // One input channel, stride 2 and output rows of whole vectors: the pixel-lane
  // forward (rows of 32 and 16 pixels, an even kernel, padding past the kernel).
  cases.push_back({{1, 7, 64}, 6, 5, 2, 2, true, 2});
  cases.push_back({{1, 6, 31}, 5, 3, 2, 1, false, 1});
  cases.push_back({{1, 5, 34}, 9, 4, 2, 0, true, 1});
  cases.push_back({{1, 5, 27}, 3, 3, 2, 3, false, 2});
  return cases;
}

struct Reference {
  DTensor y;      // conv(x) + bias
  DTensor bound;  // sum of |w| |x| (+ |bias|) per output: scales the rounding error
};

Reference ReferenceConv(const LayerSpec& spec, const Tensor& weight, const Tensor& bias, const Tensor& x) {
  test_ref::DLayer p, abs_p;
  for (int64_t i = 0; i < weight.size(); ++i) {
    p.weight.push_back(weight[i]);
    abs_p.weight.push_back(std::abs(weight[i]));
  }
  for (int64_t i = 0; i < bias.size(); ++i) {
    p.bias.push_back(bias[i]);
    abs_p.bias.push_back(std::abs(bias[i]));
  }
  DTensor dx = test_ref::ToDTensor(x), abs_x = dx;
  for (double& v : abs_x.v) v = std::abs(v);
  return {test_ref::LayerForward(spec, p, dx, false), test_ref::LayerForward(spec, abs_p, abs_x, false)};
}

// A float dot product of K terms is within K * 2^-24 * sum |terms| of the exact one.
double Tolerance(const LayerSpec& spec, double bound) {
  const int taps = spec.input.c * spec.kernel * spec.kernel + 1;
  return taps * 0x1.0p-24 * bound + 1e-7;
}

struct Epilogue {
  std::vector<float> scale, shift;
  bool relu = true;
  ConvEpilogue view() const { return {scale.data(), shift.data(), relu}; }
  double Apply(int c, double conv) const {
    const double v = scale[c] * conv + shift[c];
    return relu ? std::max(0.0, v) : v;
  }
};

Epilogue RandomEpilogue(int channels, uint64_t seed) {
  const auto scale = test_ref::RandomVector(channels, seed, -2.0, 2.0);
  const auto shift = test_ref::RandomVector(channels, seed + 1, -0.5, 0.5);
  return {{scale.begin(), scale.end()}, {shift.begin(), shift.end()}};
}

struct Inputs {
  LayerSpec spec;
  Tensor weight, bias, x;
  const float* bias_or_null() const { return bias.empty() ? nullptr : bias.data(); }
};

Inputs MakeInputs(const ConvCase& c, uint64_t seed) {
  const LayerSpec spec = c.Spec();
  return {spec,
          test_ref::RandomTensor(Shape{spec.output.c, spec.input.c, spec.kernel, spec.kernel}, seed),
          c.bias ? test_ref::RandomTensor(Shape{spec.output.c, 1, 1, 1}, seed + 1) : Tensor(),
          test_ref::RandomTensor(Shape{c.batch, spec.input.c, spec.input.h, spec.input.w}, seed + 2)};
}

// ConvForward on channel-major activations, as the layers call it; returns NCHW.
Tensor RunConvForward(const Inputs& in, int threads, const ConvEpilogue& epilogue = {}) {
  BatchActivation x, y;
  ToChannelMajor(in.x, &x);
  ConvForward(in.spec, in.weight.data(), in.bias_or_null(), x, &y, threads, epilogue);
  return FromChannelMajor(y);
}

TEST(ConvKernelsTest, ConvForwardMatchesDoubleReference) {
  test_ref::ForEachIsa([&] {
    uint64_t seed = 100;
    for (const ConvCase& c : ConvCases()) {
      SCOPED_TRACE(c.Label());
      const Inputs in = MakeInputs(c, seed += 10);
      const Reference ref = ReferenceConv(in.spec, in.weight, in.bias, in.x);
      const Tensor out = RunConvForward(in, 2);
      ASSERT_EQ(out.size(), static_cast<int64_t>(ref.y.v.size()));
      for (int64_t i = 0; i < out.size(); ++i) {
        ASSERT_NEAR(out[i], ref.y.v[i], Tolerance(in.spec, ref.bound.v[i])) << "output " << i;
      }
    }
  });
}

TEST(ConvKernelsTest, EpilogueScalesShiftsAndClamps) {
  test_ref::ForEachIsa([&] {
    uint64_t seed = 500;
    for (const ConvCase& c : ConvCases()) {
      SCOPED_TRACE(c.Label());
      const Inputs in = MakeInputs(c, seed += 10);
      const Reference ref = ReferenceConv(in.spec, in.weight, in.bias, in.x);
      Epilogue e = RandomEpilogue(c.cout, seed + 5);
      e.relu = c.kernel % 2 == 1;
      const Tensor out = RunConvForward(in, 1, e.view());
      const FeatureShape o = in.spec.output;
      for (int64_t i = 0; i < out.size(); ++i) {
        const int channel = static_cast<int>(i / (int64_t{o.h} * o.w) % o.c);
        const double tol = std::abs(e.scale[channel]) * Tolerance(in.spec, ref.bound.v[i]) + 1e-6;
        ASSERT_NEAR(out[i], e.Apply(channel, ref.y.v[i]), tol) << "output " << i;
      }
    }
  });
}

TEST(ConvKernelsTest, PixelMajorOutputKeepsTheConsumersZeroBorder) {
  test_ref::ForEachIsa([&] {
    uint64_t seed = 900;
    for (const ConvCase& c : ConvCases()) {
      SCOPED_TRACE(c.Label());
      const Inputs in = MakeInputs(c, seed += 10);
      const Reference ref = ReferenceConv(in.spec, in.weight, in.bias, in.x);
      PackedConvWeights packed;
      packed.Pack(in.spec, in.weight.data());
      PixelMajorActivation x, y;
      ToPixelMajor(in.x, c.padding + 1, &x);  // a wider border than needed is fine
      const int out_pad = 2;
      DirectConv(in.spec, packed, in.bias_or_null(), {}, x, out_pad, &y, 2);
      const FeatureShape o = in.spec.output;
      for (int n = 0; n < c.batch; ++n) {
        for (int h = -out_pad; h < o.h + out_pad; ++h) {
          for (int w = -out_pad; w < o.w + out_pad; ++w) {
            const bool inside = h >= 0 && h < o.h && w >= 0 && w < o.w;
            for (int ch = 0; ch < o.c; ++ch) {
              const float v = y.at(n, h, w)[ch];
              if (!inside) {
                ASSERT_EQ(v, 0.0f) << "border " << n << "," << h << "," << w;
                continue;
              }
              const int64_t i = ((int64_t{n} * o.c + ch) * o.h + h) * o.w + w;
              ASSERT_NEAR(v, ref.y.v[i], Tolerance(in.spec, ref.bound.v[i]));
            }
          }
        }
      }
    }
  });
}

TEST(ConvKernelsTest, FusedMaxPoolEqualsConvThenPool) {
  test_ref::ForEachIsa([&] {
    // Even and odd conv outputs (the pool drops the last odd row/column), every group width.
    const ConvCase cases[] = {{{1, 12, 16}, 32, 5, 2, 2, false, 1}, {{3, 9, 11}, 17, 3, 1, 1, true, 3},
                              {{6, 8, 10}, 64, 3, 1, 1, false, 2}, {{4, 7, 7}, 5, 2, 1, 0, true, 1},
                              {{2, 10, 13}, 100, 3, 1, 1, false, 3}};
    const LayerSpec pool = ModelSpecBuilder("p", {1, 8, 8}).MaxPool2d("p", 2, 2).Build().layers[0];
    ASSERT_TRUE(CanFuseMaxPool(pool));
    uint64_t seed = 1300;
    for (const ConvCase& c : cases) {
      SCOPED_TRACE(c.Label());
      const Inputs in = MakeInputs(c, seed += 10);
      const Reference ref = ReferenceConv(in.spec, in.weight, in.bias, in.x);
      const Epilogue e = RandomEpilogue(c.cout, seed + 5);
      const LayerSpec pool_spec =
          ModelSpecBuilder("p", in.spec.output).MaxPool2d("p", 2, 2).Build().layers[0];
      PackedConvWeights packed;
      packed.Pack(in.spec, in.weight.data());
      PixelMajorActivation x, y;
      ToPixelMajor(in.x, c.padding, &x);
      DirectConv(in.spec, packed, in.bias_or_null(), e.view(), x, 1, &y, 2, &pool_spec);
      ASSERT_EQ(y.shape(), pool_spec.output);
      const FeatureShape o = in.spec.output;
      for (int n = 0; n < c.batch; ++n) {
        for (int ch = 0; ch < o.c; ++ch) {
          for (int ph = 0; ph < o.h / 2; ++ph) {
            for (int pw = 0; pw < o.w / 2; ++pw) {
              double best = -INFINITY, tol = 0.0;
              for (int dy = 0; dy < 2; ++dy) {
                for (int dx = 0; dx < 2; ++dx) {
                  const int64_t i = ((int64_t{n} * o.c + ch) * o.h + 2 * ph + dy) * o.w + 2 * pw + dx;
                  best = std::max(best, e.Apply(ch, ref.y.v[i]));
                  tol = std::max(tol, std::abs(e.scale[ch]) * Tolerance(in.spec, ref.bound.v[i]) + 1e-6);
                }
              }
              ASSERT_NEAR(y.at(n, ph, pw)[ch], best, tol) << n << "," << ch << "," << ph << "," << pw;
            }
          }
        }
      }
    }
  });
}

TEST(ConvKernelsTest, LayoutConversionsRoundTrip) {
  test_ref::ForEachIsa([&] {
    const Tensor images = test_ref::RandomTensor(Shape{2, 3, 4, 5}, 3);
    PixelMajorActivation pm;
    ToPixelMajor(images, 1, &pm);
    EXPECT_EQ(pm.at(1, 2, 3)[2], images.at(1, 2, 2, 3));
    EXPECT_EQ(pm.at(0, -1, 0)[0], 0.0f);
    EXPECT_EQ(pm.at(1, 3, 5)[1], 0.0f);  // right border
    BatchActivation cm, back;
    ToChannelMajor(pm, &cm);
    EXPECT_EQ(0, std::memcmp(FromChannelMajor(cm).data(), images.data(), images.size() * sizeof(float)));
    ToPixelMajor(cm, 2, &pm);
    ToChannelMajor(pm, &back);
    EXPECT_EQ(0, std::memcmp(back.data(), cm.data(), cm.size() * sizeof(float)));
  });
}

TEST(ConvKernelsTest, ConvForwardIsBitIdenticalWithOneAndTwoThreads) {
  test_ref::ForEachIsa([&] {
    const ConvCase cases[] = {{{1, 96, 160}, 32, 5, 2, 2, false, 3}, {{32, 24, 40}, 32, 3, 2, 1, true, 5},
                              {{64, 6, 10}, 128, 3, 2, 1, false, 7}};
    uint64_t seed = 1700;
    for (const ConvCase& c : cases) {
      SCOPED_TRACE(c.Label());
      const Inputs in = MakeInputs(c, seed += 10);
      const Epilogue e = RandomEpilogue(c.cout, seed + 5);
      const Tensor one = RunConvForward(in, 1, e.view()), two = RunConvForward(in, 2, e.view());
      ASSERT_EQ(one.size(), two.size());
      EXPECT_EQ(0, std::memcmp(one.data(), two.data(), one.size() * sizeof(float)));
    }
  });
}

// A small network with every inference path: a fused 2x2 pool, a conv with bias and
// no batch norm, a conv whose batch norm has no ReLU, an overlapping (unfused) pool.
ModelSpec MixedSpec() {
  ModelSpecBuilder b("mixed", {3, 19, 23});
  b.Conv2d("c0", 20, 3, 1, 1, false).BatchNorm2d("b0").ReLU("r0").MaxPool2d("p0", 2, 2);
  b.Conv2d("c1", 33, 3, 2, 1, true).ReLU("r1");
  b.Conv2d("c2", 17, 1, 1, 0, false).BatchNorm2d("b2").MaxPool2d("p2", 3, 2);
  b.Conv2d("c3", 64, 2, 1, 1, false).BatchNorm2d("b3").ReLU("r3");
  return b.Flatten("f").Dropout("d", 0.5f).Linear("fc", 5, true).Build();
}

TEST(ConvKernelsTest, PredictMatchesTheUnfusedTrainingForward) {
  test_ref::ForEachIsa([&] {
    for (const ModelSpec& spec : {MixedSpec(), FrontnetSpec()}) {
      SCOPED_TRACE(spec.name);
      Network network(test_ref::RandomModel(spec, 31));
      network.ConfigureTraining({.batch_norm = BatchNormMode::kRunningStatistics, .dropout = false});
      const Tensor images = test_ref::RandomTensor(Shape{3, spec.input.c, spec.input.h, spec.input.w}, 8);
      const Tensor expected = network.TrainingForward(images, 0);
      const Tensor predicted = network.Predict(images);
      ASSERT_EQ(predicted.shape(), expected.shape());
      for (int64_t i = 0; i < expected.size(); ++i) {
        EXPECT_NEAR(predicted[i], expected[i], 1e-4 * std::max(1.0f, std::abs(expected[i]))) << i;
      }
    }
  });
}

TEST(ConvKernelsTest, PredictIsBitIdenticalWithOneAndTwoThreads) {
  test_ref::ForEachIsa([&] {
    for (const ModelSpec& spec : {MixedSpec(), FrontnetSpec()}) {
      SCOPED_TRACE(spec.name);
      Network network(test_ref::RandomModel(spec, 32));
      const Tensor images = test_ref::RandomTensor(Shape{3, spec.input.c, spec.input.h, spec.input.w}, 9);
      network.set_threads(1);
      const Tensor one = network.Predict(images);
      network.set_threads(2);
      const Tensor two = network.Predict(images);
      EXPECT_EQ(0, std::memcmp(one.data(), two.data(), one.size() * sizeof(float)));
    }
  });
}

TEST(ConvKernelsTest, PredictSeesParametersChangedThroughTrainedParameters) {
  test_ref::ForEachIsa([&] {
    const ModelSpec spec = MixedSpec();
    Network network(test_ref::RandomModel(spec, 33));
    network.ConfigureTraining({.batch_norm = BatchNormMode::kRunningStatistics, .dropout = false});
    const Tensor images = test_ref::RandomTensor(Shape{2, spec.input.c, spec.input.h, spec.input.w}, 10);
    const Tensor before = network.Predict(images);  // packs the weights
    for (const TrainedParameter& p : network.TrainedParameters()) {
      if (p.name == "c0.weight" || p.name == "c3.weight") {
        for (int64_t i = 0; i < p.value->size(); ++i) (*p.value)[i] *= -1.5f;
      }
    }
    const Tensor after = network.Predict(images);
    const Tensor expected = network.TrainingForward(images, 0);
    bool changed = false;
    for (int64_t i = 0; i < after.size(); ++i) {
      changed = changed || after[i] != before[i];
      EXPECT_NEAR(after[i], expected[i], 1e-4 * std::max(1.0f, std::abs(expected[i]))) << i;
    }
    EXPECT_TRUE(changed);
  });
}

}  // namespace
}  // namespace nanotune::nn
