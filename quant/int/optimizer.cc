#include "quant/int/optimizer.h"

#include <algorithm>
#include <cassert>

#include "quant/int/fixed_point.h"
#include "quant/int/kernels.h"

namespace nanotune::quant {
namespace {

constexpr int64_t kOneQ30 = int64_t{1} << 30;
// The first gradient's largest |g| lands near 2^23: Adam divides each element by its
// own scale, so an element many times smaller than the tensor's largest still needs
// bits of its own (fine-tuning `all` kept 90% of the float path's MAE reduction over
// 81 runs at 2^20, 96% at 2^23: docs/quant.md). Gradients beyond 2^31 saturate:
// 256x the first step's largest; Frontnet's fine-tuning runs grew by at most 8x.
// v <= 2^62 then still fits its int64.
constexpr int kReferenceBits = 23;
constexpr int64_t kGradientLimit = int64_t{1} << 31;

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
  // the rows without changing a bit. A row goes in blocks: the moments, then the
  // block's square roots at once (a level kernel), then the steps.
  constexpr int64_t kBlock = 256;
#pragma omp parallel for num_threads(threads) schedule(static) if (count >= 4096)
  for (int64_t row = 0; row < count / length; ++row) {
    const int64_t rate_q16 = lr.per_row_q16[row];
    int128 m_hat[kBlock];
    uint128 v_hat[kBlock];
    uint64_t narrow[kBlock], root[kBlock];
    for (int64_t begin = row * length; begin < (row + 1) * length; begin += kBlock) {
      const int64_t size = std::min(kBlock, (row + 1) * length - begin);
      bool wide = false;  // a v_hat of 2^64 or more: its root is ISqrt's
      for (int64_t j = 0; j < size; ++j) {
        const int64_t i = begin + j;
        const int64_t gi = Saturate<int64_t>(RoundShift<int64_t>(g.values[i], reference_exp_ - g.exponent),
                                             -kGradientLimit, kGradientLimit);
        m_[i] = static_cast<int64_t>(RoundShift<int128>(
            int128{kAdamBeta1Q30} * m_[i] + int128{kOneQ30 - kAdamBeta1Q30} * (gi << 16), 30));
        v_[i] = static_cast<int64_t>(RoundShift<int128>(
            int128{kAdamBeta2Q30} * v_[i] + int128{kOneQ30 - kAdamBeta2Q30} * (int128{gi} * gi), 30));
        m_hat[j] = DivRoundShifted(m_[i], 30, correction1);  // DivRound(m 2^30, c1), exponent ref - 16
        const int128 v_corrected = DivRoundShifted(v_[i], 30, correction2);  // DivRound(v 2^30, c2), 2 ref
        v_hat[j] = static_cast<uint128>(v_corrected < 0 ? 0 : v_corrected);
        wide |= (v_hat[j] >> 64) != 0;
        narrow[j] = static_cast<uint64_t>(v_hat[j]);
      }
      SquareRoots(narrow, size, root);  // exponent ref
      for (int64_t j = 0; wide && j < size; ++j) {
        if ((v_hat[j] >> 64) != 0) root[j] = ISqrt(v_hat[j]);
      }
      for (int64_t j = 0; j < size; ++j) {
        const int128 ratio_q16 = DivRound(m_hat[j], int128{root[j]} + 1);
        const int128 delta = RoundShift<int128>(ratio_q16 * rate_q16, 32);
        master[begin + j] = ApplyDelta(master[begin + j], static_cast<int64_t>(delta));
      }
    }
  }
}

}  // namespace nanotune::quant
