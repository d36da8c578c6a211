#include "quant/quantizer.h"

#include <algorithm>
#include <bit>
#include <cmath>
#include <stdexcept>

#include "core/data/frame_tensor.h"
#include "core/nn/network.h"
#include "quant/int/learning_rates.h"

namespace nanotune::quant {
namespace {

constexpr int kMultiplierBits = 24;   // the largest |m_c| of a layer lands near 2^24
constexpr int kWeightScaleBits = 30;  // sigma_c mantissas

int32_t RoundToInt32(double v) {
  return static_cast<int32_t>(std::clamp<long long>(std::llround(v), INT32_MIN, INT32_MAX));
}

// The smallest e with max_value <= 255 * 2^e.
int ActivationExponent(double max_value) {
  if (!(max_value > 0)) return 0;
  return static_cast<int>(std::ceil(std::log2(max_value / 255.0)));
}

// Largest post-layer activation of every spec layer over the calibration frames
// (float inference: running statistics, no dropout).
std::vector<double> LayerMaxima(const nn::Model& model, std::span<const cv::Mat> frames) {
  std::vector<double> maxima(model.spec.layers.size(), 0.0);
  constexpr size_t kChunk = 32;
  nn::Tensor images;
  for (size_t begin = 0; begin < frames.size(); begin += kChunk) {
    const size_t end = std::min(frames.size(), begin + kChunk);
    data::FramesToTensor(frames.subspan(begin, end - begin), &images);
    nn::ObserveLayerOutputs(model, images, /*threads=*/2, [&](int layer, std::span<const float> output) {
      for (const float value : output) maxima[layer] = std::max(maxima[layer], static_cast<double>(value));
    });
  }
  return maxima;
}

}  // namespace

std::vector<uint8_t> FramesToBytes(std::span<const cv::Mat> frames) {
  std::vector<uint8_t> bytes;
  for (const cv::Mat& frame : frames) {
    data::CheckFrame(frame, "frame");
    const cv::Mat contiguous = frame.isContinuous() ? frame : frame.clone();
    bytes.insert(bytes.end(), contiguous.data, contiguous.data + contiguous.total());
  }
  return bytes;
}

IntModel Quantize(const nn::Model& model, std::span<const cv::Mat> calibration_frames, const QuantizeOptions& options) {
  nn::CheckModelShapes(model);
  if (calibration_frames.empty()) throw std::invalid_argument("quantization needs at least one calibration frame");
  IntModel q = StagesFromSpec(model.spec);
  const std::vector<double> maxima = LayerMaxima(model, calibration_frames);
  int exp = 0;  // pixels
  for (Stage& s : q.stages) {
    s.in_exp = exp;
    const int last_layer = std::max({s.spec_layer, s.bn_layer, s.relu_layer});
    if (s.kind == StageKind::kConv) s.out_exp = ActivationExponent(maxima[last_layer] * options.clip_fraction);
    else if (s.kind == StageKind::kLinear) s.out_exp = kOutputExponent;
    else s.out_exp = exp;
    exp = s.out_exp;
    if (!s.has_parameters()) continue;

    const nn::LayerParameters& p = model.layers[s.spec_layer];
    const int taps = s.taps();
    std::vector<double> sigma(s.out_c), multiplier(s.out_c), offset(s.out_c);
    for (int c = 0; c < s.out_c; ++c) {
      double max_abs = 0;
      for (int k = 0; k < taps; ++k) max_abs = std::max(max_abs, std::abs(double{p.weight[int64_t{c} * taps + k]}));
      sigma[c] = max_abs > 0 ? max_abs / 127.0 : 1e-12;
      double scale = 1.0, shift = p.bias.empty() ? 0.0 : p.bias[c];
      if (s.bn_layer >= 0) {
        const nn::LayerParameters& bn = model.layers[s.bn_layer];
        const double g = bn.weight[c] / std::sqrt(double{bn.running_var[c]} + nn::kBatchNormEps);
        scale = g;
        shift = bn.bias[c] + (shift - bn.running_mean[c]) * g;
      }
      multiplier[c] = scale * sigma[c];
      offset[c] = shift;
    }
    const double max_m = *std::max_element(multiplier.begin(), multiplier.end(),
                                           [](double a, double b) { return std::abs(a) < std::abs(b); });
    s.scale_shift = std::clamp(kMultiplierBits - static_cast<int>(std::ceil(std::log2(std::abs(max_m) + 1e-300))), 0, 62);
    s.offset_exp = s.kind == StageKind::kLinear ? -24 : s.out_exp - 16;
    const double max_sigma = *std::max_element(sigma.begin(), sigma.end());
    s.weight_scale_shift = kWeightScaleBits - static_cast<int>(std::ceil(std::log2(max_sigma)));
    s.weight_master.resize(int64_t{s.out_c} * taps);
    s.multiplier.resize(s.out_c);
    s.offset.resize(s.out_c);
    s.weight_scale.resize(s.out_c);
    for (int c = 0; c < s.out_c; ++c) {
      for (int k = 0; k < taps; ++k) {
        const double w = p.weight[int64_t{c} * taps + k] / sigma[c];
        s.weight_master[int64_t{c} * taps + k] = RoundToInt32(std::clamp(w, -127.0, 127.0) * 65536.0);
      }
      s.multiplier[c] = RoundToInt32(std::ldexp(multiplier[c], s.scale_shift));
      s.offset[c] = RoundToInt32(std::ldexp(offset[c], -s.offset_exp));
      s.weight_scale[c] = RoundToInt32(std::ldexp(sigma[c], s.weight_scale_shift));
    }
    RefreshWeights(s);
  }
  CheckIntModel(q);
  return q;
}

nn::Model Dequantize(const IntModel& q, const nn::ModelSpec& spec) {
  CheckIntModel(q);
  nn::Model model = nn::InitModel(spec, 0);
  for (const Stage& s : q.stages) {
    if (!s.has_parameters()) continue;
    if (s.spec_layer >= static_cast<int>(spec.layers.size())) {
      throw std::invalid_argument("integer model '" + q.name + "' does not match the model description");
    }
    nn::LayerParameters& p = model.layers[s.spec_layer];
    const int taps = s.taps();
    for (int c = 0; c < s.out_c; ++c) {
      const double sigma = std::ldexp(static_cast<double>(s.weight_scale[c]), -s.weight_scale_shift);
      const double m = std::ldexp(static_cast<double>(s.multiplier[c]), -s.scale_shift);
      const double offset = std::ldexp(static_cast<double>(s.offset[c]), s.offset_exp);
      // With batch norm: the conv keeps sigma, the BN carries m / sigma; without, the
      // layer's weights carry m and its bias the offset.
      const double row_scale = s.bn_layer >= 0 ? sigma : m;
      for (int k = 0; k < taps; ++k) {
        p.weight[int64_t{c} * taps + k] = static_cast<float>(s.weight[int64_t{c} * taps + k] * row_scale);
      }
      if (s.bn_layer >= 0) {
        nn::LayerParameters& bn = model.layers[s.bn_layer];
        bn.weight[c] = static_cast<float>(m / sigma);
        bn.bias[c] = static_cast<float>(offset);
        bn.running_mean[c] = 0.0f;
        bn.running_var[c] = 1.0f - nn::kBatchNormEps;
        if (!p.bias.empty()) p.bias[c] = 0.0f;
      } else if (!p.bias.empty()) {
        p.bias[c] = static_cast<float>(offset);
      } else if (s.offset[c] != 0) {
        throw std::invalid_argument("layer " + spec.layers[s.spec_layer].name +
                                    " has an offset but neither a bias nor a batch norm to carry it");
      }
    }
  }
  return model;
}

std::vector<LearningRates> AdamLearningRates(const IntTrainer& trainer, const IntModel& model,
                                             const nn::Model& float_model, double lr) {
  // The host reads the variances and the rate; the integer library does the arithmetic.
  RunningVarianceBits variances(float_model.layers.size());
  for (size_t l = 0; l < float_model.layers.size(); ++l) {
    const nn::Tensor& var = float_model.layers[l].running_var;
    for (int64_t c = 0; c < var.size(); ++c) variances[l].push_back(std::bit_cast<uint32_t>(var[c]));
  }
  return AdamLearningRatesQ(trainer, model, variances, std::bit_cast<uint64_t>(lr));
}

}  // namespace nanotune::quant
