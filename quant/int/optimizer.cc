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
// 81 runs at 2^20, 96% at 2^23: docs/quant.md). AdamMoments saturates gradients
// beyond 2^31: 256x the first step's largest; Frontnet's fine-tuning runs grew by at
// most 8x. v <= 2^62 then still fits its int64.
constexpr int kReferenceBits = 23;

int32_t ApplyDelta(int32_t master, int64_t delta) {
  return static_cast<int32_t>(Saturate<int64_t>(int64_t{master} - delta, INT32_MIN, INT32_MAX));
}

// Adam's bias corrections as one factor a step, as torch.optim.Adam's step size:
// mhat / (sqrt(vhat) + eps) = k m / (sqrt(v) + eps sqrt(c2)) with k = sqrt(c2) / c1, so
// an element costs one division, where dividing m and v by c1 and c2 cost four. sqrt(v)
// keeps kRootFractionBits below the reference, so that small elements keep the
// resolution vhat's larger values gave them.
constexpr int kRootFractionBits = 8;
constexpr uint64_t kShiftedRootBelow = uint64_t{1} << (62 - 2 * kRootFractionBits);  // v << 16 < 2^62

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
  const int64_t c1_q30 = kOneQ30 - beta1_power_q30_, c2_q30 = kOneQ30 - beta2_power_q30_;
  // eps sqrt(c2) at the root's resolution, eps being one unit of the reference:
  // sqrt(c2_q30 2^(2F + 30)) 2^-30 = sqrt(c2) 2^F. And k = sqrt(c2) in Q30 over c1.
  const int64_t eps_root = static_cast<int64_t>(
      RoundShift<uint128>(ISqrt(uint128(c2_q30) << (2 * kRootFractionBits + 30)), 30));
  const int64_t k_q30 = static_cast<int64_t>(DivRound(int128(ISqrt(uint128(c2_q30) << 30)) << 30, int128{c1_q30}));
  const int64_t count = static_cast<int64_t>(master.size()), length = lr.row_length;
  assert(count % length == 0);
  // Rows (a learning rate each) are independent, and so are elements: threads share
  // the rows without changing a bit. A row goes in blocks: the moments, then the
  // block's square roots at once (a level kernel), then the steps.
  constexpr int64_t kBlock = 256;
#pragma omp parallel for num_threads(threads) schedule(static) if (count >= 4096)
  for (int64_t row = 0; row < count / length; ++row) {
    const int64_t rate_q16 = static_cast<int64_t>(RoundShift<int128>(int128{lr.per_row_q16[row]} * k_q30, 30));
    uint64_t root_input[kBlock], root[kBlock];
    for (int64_t begin = row * length; begin < (row + 1) * length; begin += kBlock) {
      const int64_t size = std::min(kBlock, (row + 1) * length - begin);
      // m at exponent ref - 16, v at 2 ref (<= 2^62)
      AdamMoments(g.values.data() + begin, size, reference_exp_ - g.exponent, kOneQ30 - kAdamBeta1Q30,
                  kOneQ30 - kAdamBeta2Q30, 2 * kRootFractionBits, m_.data() + begin, v_.data() + begin, root_input);
      SquareRoots(root_input, size, root);
      for (int64_t j = 0; j < size; ++j) {
        const int64_t i = begin + j;
        // sqrt(v) at exponent ref - kRootFractionBits (the large ones' last bits are 0);
        // which were shifted is AdamMoments' rule for root_shift 2 kRootFractionBits
        const bool shifted = static_cast<uint64_t>(v_[i]) < kShiftedRootBelow;
        const int64_t root_f = static_cast<int64_t>(shifted ? root[j] : root[j] << kRootFractionBits);
        const int64_t ratio_q16 = DivRound64(m_[i] * (int64_t{1} << kRootFractionBits), root_f + eps_root);
        const int128 delta = RoundShift<int128>(int128{ratio_q16} * rate_q16, 32);
        master[i] = ApplyDelta(master[i], static_cast<int64_t>(delta));
      }
    }
  }
}

}  // namespace nanotune::quant
