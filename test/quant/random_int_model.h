#pragma once
// Random integer stages and models for the quant tests.

#include <cstdint>
#include <random>

#include "core/nn/model_spec.h"
#include "quant/int/int_model.h"

namespace nanotune::quant::testing {

inline int UniformInt(std::mt19937_64& rng, int lo, int hi) {
  return lo + static_cast<int>(rng() % static_cast<uint64_t>(hi - lo + 1));
}

// Random int8 weights, multipliers near 2^20, offsets and exponents for a parameter stage.
inline void RandomizeParameters(Stage& s, std::mt19937_64& rng) {
  const int64_t weights = int64_t{s.out_c} * s.taps();
  s.weight_master.resize(weights);
  for (auto& w : s.weight_master) w = UniformInt(rng, -127 * 65536, 127 * 65536);
  RefreshWeights(s);
  s.multiplier.resize(s.out_c);
  s.offset.resize(s.out_c);
  s.weight_scale.assign(s.out_c, 1 << 20);
  s.weight_scale_shift = 30;
  for (int c = 0; c < s.out_c; ++c) {
    s.multiplier[c] = UniformInt(rng, 1 << 19, 1 << 21) * (UniformInt(rng, 0, 5) == 0 ? -1 : 1);
    s.offset[c] = UniformInt(rng, -(1 << 20), 1 << 20);
  }
}

// A small network: conv-bn-relu, pool, conv-bn-relu, flatten, dropout, fc.
inline nn::ModelSpec SmallSpec(float dropout = 0.5f) {
  nn::ModelSpecBuilder b("small", {1, 12, 16});
  b.Conv2d("c0", 4, 3, 2, 1, false).BatchNorm2d("b0").ReLU("r0").MaxPool2d("p0", 2, 2);
  b.Conv2d("c1", 6, 3, 1, 1, false).BatchNorm2d("b1").ReLU("r1");
  b.Flatten("flatten").Dropout("dropout", dropout).Linear("fc", 4, true);
  return b.Build();
}

// Exponents chosen so activations stay inside uint8 for random inputs.
inline IntModel RandomIntModel(const nn::ModelSpec& spec, uint64_t seed) {
  std::mt19937_64 rng(seed);
  IntModel model = StagesFromSpec(spec);
  int exp = 0;
  for (Stage& s : model.stages) {
    s.in_exp = exp;
    if (s.has_parameters()) {
      RandomizeParameters(s, rng);
      // acc ~ taps * 127 * 255 / 4; m ~ 2^20 * 2^-S: pick S so y ~ 2^6 in output units.
      s.out_exp = s.kind == StageKind::kLinear ? kOutputExponent : exp - 2;
      s.scale_shift = 20 + 13 - (s.out_exp - exp) - 6;
      s.offset_exp = s.kind == StageKind::kLinear ? -24 : s.out_exp - 16;
    } else {
      s.out_exp = exp;
    }
    exp = s.out_exp;
  }
  CheckIntModel(model);
  return model;
}

}  // namespace nanotune::quant::testing
