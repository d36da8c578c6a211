#include "quant/int/optimizer.h"

#include <cassert>

#include "quant/int/fixed_point.h"

namespace nanotune::quant {
namespace {

constexpr int64_t kOneQ30 = int64_t{1} << 30;
constexpr int kReferenceBits = 20;  // the first gradient's largest |g| lands near 2^20
constexpr int64_t kGradientLimit = int64_t{1} << 30;

int32_t ApplyDelta(int32_t master, int64_t delta) {
  return static_cast<int32_t>(Saturate<int64_t>(int64_t{master} - delta, INT32_MIN, INT32_MAX));
}

}  // namespace

void SgdStep(std::span<int32_t> master, const GradientView& g, int lr_exp) {
  assert(master.size() == g.values.size());
  for (size_t i = 0; i < master.size(); ++i) {
    master[i] = ApplyDelta(master[i], RoundShift<int64_t>(g.values[i], -(g.exponent + lr_exp)));
  }
}

void FixedPointAdam::Step(std::span<int32_t> master, const GradientView& g, const LearningRates& lr, int threads) {
  assert(master.size() == g.values.size());
  if (!started_) {
    uint64_t max_abs = 0;
    for (int64_t v : g.values) max_abs = std::max(max_abs, AbsU(v));
    // An all-zero first gradient leaves the exponent where the gradient is.
    reference_exp_ = g.exponent + (max_abs == 0 ? 0 : BitLength(max_abs) - kReferenceBits);
    m_.assign(master.size(), 0);
    v_.assign(master.size(), 0);
    started_ = true;
  }
  ++steps_;
  beta1_power_q30_ = RoundShift<int64_t>(beta1_power_q30_ * kAdamBeta1Q30, 30);
  beta2_power_q30_ = RoundShift<int64_t>(beta2_power_q30_ * kAdamBeta2Q30, 30);
  const Reciprocal64 correction1(kOneQ30 - beta1_power_q30_), correction2(kOneQ30 - beta2_power_q30_);
  const int64_t count = static_cast<int64_t>(master.size()), length = lr.row_length;
  assert(count % length == 0);
  // Rows (a learning rate each) are independent, and so are elements: threads share
  // the rows without changing a bit.
#pragma omp parallel for num_threads(threads) schedule(static) if (count >= 4096)
  for (int64_t row = 0; row < count / length; ++row) {
    const int64_t rate_q16 = lr.per_row_q16[row];
    for (int64_t i = row * length; i < (row + 1) * length; ++i) {
      const int64_t gi = Saturate<int64_t>(RoundShift<int64_t>(g.values[i], reference_exp_ - g.exponent),
                                           -kGradientLimit, kGradientLimit);
      m_[i] = static_cast<int64_t>(RoundShift<int128>(
          int128{kAdamBeta1Q30} * m_[i] + int128{kOneQ30 - kAdamBeta1Q30} * (gi << 16), 30));
      v_[i] = static_cast<int64_t>(RoundShift<int128>(
          int128{kAdamBeta2Q30} * v_[i] + int128{kOneQ30 - kAdamBeta2Q30} * (int128{gi} * gi), 30));
      const int128 m_hat = DivRoundShifted(m_[i], 30, correction1);  // DivRound(m 2^30, c1), exponent ref - 16
      const int128 v_hat = DivRoundShifted(v_[i], 30, correction2);  // DivRound(v 2^30, c2), exponent 2 ref
      const int128 root = ISqrt(static_cast<uint128>(v_hat < 0 ? 0 : v_hat));  // exponent ref
      const int128 ratio_q16 = DivRound(m_hat, root + 1);
      const int128 delta = RoundShift<int128>(ratio_q16 * rate_q16, 32);
      master[i] = ApplyDelta(master[i], static_cast<int64_t>(delta));
    }
  }
}

}  // namespace nanotune::quant
