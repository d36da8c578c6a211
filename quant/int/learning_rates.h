#pragma once
// Adam's learning rates in master units, in integer arithmetic: the integer (GAP8)
// fine-tune steps each parameter by `lr` in the float model's units (weights as
// unfolded conv weights, multipliers as batch-norm gamma, offsets as beta / bias).
//
// With lr = L 2^l (its IEEE significand and exponent, ieee.h), sigma_c = weight_scale
// 2^-weight_scale_shift and the batch-norm variance v_c (float32 bits) plus eps
// (nn::kBatchNormEps, its bits a compile-time constant), each rate in Q16 is
//   weight:      lr / (sigma_c 2^-16)                 (master units: 2^-16 of an int8 step)
//   multiplier:  lr sigma_c / sqrt(v_c + eps) 2^S     (m_c 2^-S = gamma_c sigma_c / sqrt(v_c + eps))
//   offset:      lr 2^-e_b
// times 2^16, rounded to nearest (ties up) from the exact quotient: v_c + eps is summed
// exactly in 128 bits (variance bits below 2^-104 are dropped), its square root is the
// floor of ISqrt over 63 significant bits (a relative error below 2^-62), and the
// division is exact up to that root. The float path did the same in double
// (quant/quantizer.cc until 2026-12-24): the rates agree to a relative 2^-50 or one Q16
// unit, which changes the training bits, not what they mean.

#include <cstdint>
#include <vector>

#include "quant/int/int_model.h"
#include "quant/int/int_trainer.h"
#include "quant/int/optimizer.h"

namespace nanotune::quant {

// By spec layer, the float32 IEEE bits of its BatchNorm running variances (empty for a
// layer without them): what the host reads from the float model (or file).
using RunningVarianceBits = std::vector<std::vector<uint32_t>>;

// Throws std::invalid_argument naming the value for a learning rate that is not a
// positive finite number, a variance that is negative or not finite, a zero weight
// scale, or a rate that does not fit 62 bits.
std::vector<LearningRates> AdamLearningRatesQ(const IntTrainer& trainer, const IntModel& model,
                                              const RunningVarianceBits& running_var_bits, uint64_t lr_bits);

}  // namespace nanotune::quant
