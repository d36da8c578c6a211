#include "quant/int/learning_rates.h"

#include <bit>
#include <stdexcept>
#include <string>

#include "core/nn/model_spec.h"
#include "quant/int/fixed_point.h"
#include "quant/int/ieee.h"

namespace nanotune::quant {
namespace {

constexpr uint32_t kBatchNormEpsBits = std::bit_cast<uint32_t>(nn::kBatchNormEps);  // compile time
constexpr int kDroppedBelowEps = 64;  // variance bits below eps 2^-64 do not count

// round(n 2^e / d) for 0 < n < 2^126, 0 < d < 2^64, ties up. The quotient's floor
// loses nothing: RoundShift of floor(N / d) by k >= 1 is the rounded N / (d 2^k).
int64_t RoundedRatio(uint128 n, int e, uint64_t d, const std::string& what) {
  const int up = 126 - BitLength(n);
  const uint128 q = (n << up) / d;
  e -= up;
  uint128 result;
  if (e >= 0) {
    if (e > 0 && BitLength(q) + e > 62) throw std::invalid_argument(what + ": the learning rate does not fit 62 bits");
    result = q << e;
  } else if (-e > 127) {
    result = 0;
  } else {
    result = (q + (uint128{1} << (-e - 1))) >> -e;
  }
  if (result >= (uint128{1} << 62)) throw std::invalid_argument(what + ": the learning rate does not fit 62 bits");
  return static_cast<int64_t>(result);
}

// sqrt(v + eps) as root 2^exponent, root < 2^63 with 62 or 63 significant bits.
struct Root {
  uint64_t root;
  int exponent;
};
Root SqrtVariancePlusEps(uint32_t variance_bits, const std::string& what) {
  const NonNegativeFloat v = DecodeNonNegativeFloat(variance_bits, what);
  const NonNegativeFloat eps = DecodeNonNegativeFloat(kBatchNormEpsBits, "eps");
  int e0 = eps.exponent;
  if (v.significand != 0) e0 = std::max(std::min(v.exponent, eps.exponent), eps.exponent - kDroppedBelowEps);
  uint128 sum = uint128{eps.significand} << (eps.exponent - e0);
  if (v.significand != 0) {
    const int shift = v.exponent - e0;
    if (shift >= 0) {
      if (shift + BitLength(uint64_t{v.significand}) > 120) throw std::invalid_argument(what + " is too large");
      sum += uint128{v.significand} << shift;
    } else {
      sum += uint128{v.significand} >> -shift;
    }
  }
  int up = 126 - BitLength(sum);
  if ((e0 - up) % 2 != 0) --up;  // an even exponent: its half is the root's
  return {ISqrt(sum << up), (e0 - up) / 2};
}

std::string Channel(const Stage& s, int c) {
  return "stage " + std::to_string(s.spec_layer) + " channel " + std::to_string(c);
}

}  // namespace

std::vector<LearningRates> AdamLearningRatesQ(const IntTrainer& trainer, const IntModel& model,
                                              const RunningVarianceBits& running_var_bits, uint64_t lr_bits) {
  const PositiveDouble lr = DecodePositiveDouble(lr_bits, "the learning rate");
  std::vector<LearningRates> rates;
  for (const TrainedTensor& t : trainer.trained()) {
    const Stage& s = model.stages[t.stage];
    LearningRates r;
    r.row_length = t.role == TensorRole::kWeight ? s.taps() : 1;
    for (int c = 0; c < s.out_c; ++c) {
      const std::string what = Channel(s, c);
      const int32_t ws = s.weight_scale[c];
      if (ws <= 0 && t.role != TensorRole::kOffset) {
        throw std::invalid_argument(what + ": weight scale " + std::to_string(ws) + " is not positive");
      }
      int64_t units_q16 = 0;
      switch (t.role) {
        case TensorRole::kWeight:  // L 2^l 2^(wss + 16) / ws, in Q16
          units_q16 = RoundedRatio(lr.significand, lr.exponent + s.weight_scale_shift + 32, static_cast<uint64_t>(ws), what);
          break;
        case TensorRole::kMultiplier: {
          if (s.bn_layer < 0 || s.bn_layer >= static_cast<int>(running_var_bits.size()) ||
              c >= static_cast<int>(running_var_bits[s.bn_layer].size())) {
            throw std::invalid_argument(what + ": no batch-norm running variance given");
          }
          const Root root = SqrtVariancePlusEps(running_var_bits[s.bn_layer][c], what + ": running variance");
          units_q16 = RoundedRatio(uint128{lr.significand} * static_cast<uint64_t>(ws),
                                   lr.exponent - s.weight_scale_shift + s.scale_shift + 16 - root.exponent, root.root,
                                   what);
          break;
        }
        case TensorRole::kOffset:  // L 2^(l - e_b + 16)
          units_q16 = RoundedRatio(lr.significand, lr.exponent - s.offset_exp + 16, 1, what);
          break;
      }
      r.per_row_q16.push_back(units_q16);
    }
    rates.push_back(std::move(r));
  }
  return rates;
}

}  // namespace nanotune::quant
