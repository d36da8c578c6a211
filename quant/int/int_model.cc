#include "quant/int/int_model.h"

#include <bit>
#include <cassert>
#include <cstdio>

#include <stdexcept>
#include <string>

#include "quant/int/fixed_point.h"

namespace nanotune::quant {

IntModel StagesFromSpec(const nn::ModelSpec& spec) {
  IntModel model;
  model.name = spec.name;
  model.in_c = spec.input.c;
  model.in_h = spec.input.h;
  model.in_w = spec.input.w;
  const int layers = static_cast<int>(spec.layers.size());
  auto unsupported = [&](int i, const std::string& why) {
    throw std::invalid_argument("layer " + spec.layers[i].name + " (" + std::string(nn::ToString(spec.layers[i].kind)) +
                                "): " + why + " is not supported by the integer path");
  };
  for (int i = 0; i < layers; ++i) {
    const nn::LayerSpec& l = spec.layers[i];
    Stage st;
    st.in_c = l.input.c;
    st.in_h = l.input.h;
    st.in_w = l.input.w;
    st.out_c = l.output.c;
    st.out_h = l.output.h;
    st.out_w = l.output.w;
    st.spec_layer = i;
    switch (l.kind) {
      case nn::LayerKind::kConv2d:
        st.kind = StageKind::kConv;
        st.kernel = l.kernel;
        st.stride = l.stride;
        st.padding = l.padding;
        if (i + 1 < layers && spec.layers[i + 1].kind == nn::LayerKind::kBatchNorm2d) st.bn_layer = ++i;
        if (i + 1 >= layers || spec.layers[i + 1].kind != nn::LayerKind::kReLU) unsupported(i, "a conv without ReLU");
        st.relu_layer = ++i;
        break;
      case nn::LayerKind::kMaxPool2d:
        st.kind = StageKind::kMaxPool;
        st.kernel = l.kernel;
        st.stride = l.stride;
        if (l.padding != 0) unsupported(i, "padding");
        break;
      case nn::LayerKind::kDropout:
        st.kind = StageKind::kDropout;
        st.dropout_drop_q31 = DropRatioQ31(std::bit_cast<uint32_t>(l.dropout_p), l.name);
        break;
      case nn::LayerKind::kFlatten: continue;
      case nn::LayerKind::kLinear:
        if (i != layers - 1) unsupported(i, "a linear layer before the last");
        st.kind = StageKind::kLinear;
        st.in_c = static_cast<int>(l.input.count());
        st.in_h = st.in_w = 1;
        st.out_exp = kOutputExponent;
        break;
      default: unsupported(i, "a layer outside a conv block");
    }
    model.stages.push_back(std::move(st));
  }
  return model;
}

int32_t DropRatioQ31(uint32_t float_bits, const std::string& layer) {
  const int biased_exp = static_cast<int>((float_bits >> 23) & 0xffu);
  const uint32_t mantissa = float_bits & 0x7fffffu;
  const bool negative = (float_bits >> 31) != 0;
  // p = significand 2^(biased_exp - 150) for normal floats, so p 2^31 = significand
  // 2^(biased_exp - 119); p < 1 means biased_exp <= 126.
  if ((negative && (float_bits << 1) != 0) || biased_exp >= 127) {
    char bits[16];
    std::snprintf(bits, sizeof bits, "0x%08x", float_bits);
    throw std::invalid_argument("dropout " + layer + ": ratio with float bits " + bits +
                                " is outside [0, 1) and cannot be honoured by the integer path");
  }
  if (biased_exp == 0) return 0;  // zero or subnormal (below 2^-126): rounds to 0
  const int64_t significand = int64_t{mantissa | 0x800000u};
  const int shift = biased_exp - 119;
  if (shift >= 0) return static_cast<int32_t>(significand << shift);  // shift <= 7: below 2^31
  if (shift < -40) return 0;
  return static_cast<int32_t>(RoundShift<int64_t>(significand, -shift));
}

void RefreshWeights(Stage& stage) {
  stage.weight.resize(stage.weight_master.size());
  for (size_t i = 0; i < stage.weight_master.size(); ++i) {
    stage.weight[i] = static_cast<int8_t>(
        Saturate<int32_t>(RoundShift<int32_t>(stage.weight_master[i], kWeightMasterFractionBits), -127, 127));
  }
  stage.weight_words.clear();
  stage.channel_words.clear();
  stage.transposed_pairs.clear();
  const int64_t weights = int64_t{stage.out_c} * stage.taps();
  if (stage.kind != StageKind::kConv || static_cast<int64_t>(stage.weight.size()) != weights) return;
  // Only the layouts the AVX-512 kernels read for this shape (they pack any other
  // themselves): a step refreshes every trained conv.
  if (DirectConvShape(stage)) {
    stage.channel_words.resize(weights / 4);
    PackChannelWords(stage, stage.channel_words.data());
  } else {
    stage.weight_words.resize(int64_t{stage.out_c} * ((stage.taps() + 3) / 4));
    PackWeightWords(stage, stage.weight_words.data());
  }
  if (DirectTransposedShape(stage)) {
    stage.transposed_pairs.resize(int64_t{stage.taps()} * ((stage.out_c + 1) / 2));
    PackTransposedPairs(stage, stage.transposed_pairs.data());
  }
}

// Each word is written once, in order.
void PackWeightWords(const Stage& stage, int32_t* words) {
  const int64_t taps = stage.taps(), groups = (taps + 3) / 4;
  for (int64_t oc = 0; oc < stage.out_c; ++oc) {
    const int8_t* w = stage.weight.data() + oc * taps;
    for (int64_t g = 0; g < groups; ++g) {
      uint32_t word = 0;  // taps 4g..4g+3, 0 past the last
      for (int64_t j = 0; j < 4 && 4 * g + j < taps; ++j) {
        word |= uint32_t{static_cast<uint8_t>(w[4 * g + j])} << (8 * j);
      }
      *words++ = static_cast<int32_t>(word);
    }
  }
}

void PackChannelWords(const Stage& stage, int32_t* words) {
  assert(stage.in_c % 4 == 0);
  const int64_t taps = stage.taps(), area = int64_t{stage.kernel} * stage.kernel, channel_groups = stage.in_c / 4;
  for (int64_t oc = 0; oc < stage.out_c; ++oc) {
    for (int64_t tap = 0; tap < area; ++tap) {
      const int8_t* column = stage.weight.data() + oc * taps + tap;  // input channel ic at column[ic * area]
      for (int64_t g = 0; g < channel_groups; ++g) {
        uint32_t word = 0;
        for (int64_t j = 0; j < 4; ++j) word |= uint32_t{static_cast<uint8_t>(column[(4 * g + j) * area])} << (8 * j);
        *words++ = static_cast<int32_t>(word);
      }
    }
  }
}

void PackTransposedPairs(const Stage& stage, int32_t* pairs_out) {
  const int64_t taps = stage.taps(), pairs = (stage.out_c + 1) / 2;
  auto half = [&](int64_t oc, int64_t t) {  // an odd out_c's last pair ends in zero
    return oc < stage.out_c ? uint32_t{static_cast<uint16_t>(int16_t{stage.weight[oc * taps + t]})} : 0u;
  };
  for (int64_t t = 0; t < taps; ++t) {
    for (int64_t q = 0; q < pairs; ++q) {
      *pairs_out++ = static_cast<int32_t>(half(2 * q, t) | (half(2 * q + 1, t) << 16));
    }
  }
}

bool DirectConvShape(const Stage& stage) {
  return stage.kind == StageKind::kConv && stage.in_c % 4 == 0 && (stage.stride == 1 || stage.stride == 2);
}

bool DirectTransposedShape(const Stage& stage) {
  return stage.kind == StageKind::kConv && (stage.stride == 1 || stage.stride == 2);
}

bool HasChannelWords(const Stage& stage) {
  return stage.kind == StageKind::kConv && stage.in_c % 4 == 0 &&
         static_cast<int64_t>(stage.channel_words.size()) == int64_t{stage.out_c} * stage.taps() / 4;
}

bool HasTransposedPairs(const Stage& stage) {
  return stage.kind == StageKind::kConv &&
         static_cast<int64_t>(stage.transposed_pairs.size()) ==
             int64_t{stage.in_c} * stage.kernel * stage.kernel * ((stage.out_c + 1) / 2);
}

bool HasWeightWords(const Stage& stage) {
  const int64_t groups = (int64_t{stage.taps()} + 3) / 4;
  return stage.kind == StageKind::kConv && static_cast<int64_t>(stage.weight_words.size()) == stage.out_c * groups;
}

void CheckIntModel(const IntModel& model) {
  auto fail = [&](size_t s, const std::string& what) {
    throw std::invalid_argument("integer model '" + model.name + "': stage " + std::to_string(s) + ": " + what);
  };
  // Every dimension within 2^20, so that products of three stay inside int64.
  constexpr int kMaxDimension = 1 << 20;
  constexpr int64_t kMaxTaps = 1 << 16;
  const auto bad_dimension = [](int v) { return v < 1 || v > kMaxDimension; };
  if (bad_dimension(model.in_c) || bad_dimension(model.in_h) || bad_dimension(model.in_w)) {
    throw std::invalid_argument("integer model '" + model.name + "': bad input shape");
  }
  int c = model.in_c, h = model.in_h, w = model.in_w;
  for (size_t s = 0; s < model.stages.size(); ++s) {
    const Stage& st = model.stages[s];
    for (int v : {st.in_c, st.in_h, st.in_w, st.out_c, st.out_h, st.out_w, st.kernel}) {
      if (bad_dimension(v)) fail(s, "dimension " + std::to_string(v) + " outside 1.." + std::to_string(kMaxDimension));
    }
    // The int32 accumulators are exact: 65536 x 127 x 255 < 2^31.
    if (int64_t{st.in_c} * st.kernel * st.kernel > kMaxTaps) {
      fail(s, std::to_string(int64_t{st.in_c} * st.kernel * st.kernel) + " taps per output, more than " +
                  std::to_string(kMaxTaps) + " (int32 accumulators)");
    }
    // A linear or dropout stage may follow a Flatten: only the element count must agree.
    const bool flat = st.kind == StageKind::kLinear || st.kind == StageKind::kDropout;
    if (flat ? st.in_count() != int64_t{c} * h * w : (st.in_c != c || st.in_h != h || st.in_w != w)) {
      fail(s, "input shape does not match the previous stage's output");
    }
    if (st.kernel < 1 || st.stride < 1 || st.padding < 0) fail(s, "bad kernel, stride or padding");
    if (st.has_parameters() && st.out_c > 512) fail(s, "more than 512 output channels (int32 input gradient)");
    if (st.has_parameters()) {
      const size_t weights = static_cast<size_t>(st.out_c) * st.taps();
      if (st.weight_master.size() != weights || st.multiplier.size() != size_t(st.out_c) ||
          st.offset.size() != size_t(st.out_c) || st.weight_scale.size() != size_t(st.out_c)) {
        fail(s, "parameter sizes do not match " + std::to_string(st.out_c) + " channels x " +
                    std::to_string(st.taps()) + " taps");
      }
      if (st.scale_shift < 0 || st.scale_shift > 62) fail(s, "scale shift out of range");
      if (st.out_exp - st.offset_exp < 0 || st.out_exp - st.offset_exp > 40) fail(s, "offset exponent out of range");
      const int rescale = st.offset_exp - (st.in_exp - st.scale_shift);
      if (rescale < -30 || rescale > 62) fail(s, "multiplier exponents out of range");
    }
    if (st.kind == StageKind::kConv &&
        (st.out_h != nn::ConvOutputSize(h, st.kernel, st.stride, st.padding) ||
         st.out_w != nn::ConvOutputSize(w, st.kernel, st.stride, st.padding))) {
      fail(s, "output shape does not follow from kernel, stride and padding");
    }
    if (st.kind == StageKind::kMaxPool &&
        (st.out_c != c || st.out_h != nn::ConvOutputSize(h, st.kernel, st.stride, 0) ||
         st.out_w != nn::ConvOutputSize(w, st.kernel, st.stride, 0))) {
      fail(s, "max-pool output shape");
    }
    if (st.kind == StageKind::kDropout && st.out_count() != st.in_count()) {
      fail(s, "dropout changes the shape");
    }
    if (st.dropout_drop_q31 < 0 || (st.kind != StageKind::kDropout && st.dropout_drop_q31 != 0)) {
      fail(s, "dropout ratio " + std::to_string(st.dropout_drop_q31) + " * 2^-31");
    }
    if (s + 1 < model.stages.size() && model.stages[s + 1].in_exp != st.out_exp && st.kind != StageKind::kLinear) {
      fail(s, "output exponent differs from the next stage's input exponent");
    }
    c = st.out_c;
    h = st.out_h;
    w = st.out_w;
  }
  if (model.stages.empty() || model.stages.back().kind != StageKind::kLinear) {
    throw std::invalid_argument("integer model '" + model.name + "': the last stage must be the linear layer");
  }
}

}  // namespace nanotune::quant
