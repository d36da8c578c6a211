#pragma once
// Fixed-point optimizers for the int32 master copies (docs/quant.md, "Optimizers"):
// SGD with a power-of-two learning rate and Adam with integer moments, an exact
// integer square root and a rounded integer division per parameter.

#include <cstdint>
#include <span>
#include <vector>

namespace nanotune::quant {

// A parameter gradient: values (int64) meaning value * 2^exponent per master unit.
struct GradientView {
  std::span<const int64_t> values;
  int exponent = 0;
};

// master -= RoundShift(g, -(exponent + lr_exp)): lr = 2^lr_exp in master units.
void SgdStep(std::span<int32_t> master, const GradientView& gradient, int lr_exp);

// Betas in Q30: torch.optim.Adam's 0.9 and 0.999.
inline constexpr int64_t kAdamBeta1Q30 = 966367642;
inline constexpr int64_t kAdamBeta2Q30 = 1072668082;

// Learning rate in master units for element i: lr[i / row_length] * 2^-16.
struct LearningRates {
  std::vector<int64_t> per_row_q16;
  int64_t row_length = 1;
};

class FixedPointAdam {
 public:
  // Steps `master` by the Adam update of `gradient`. The tensor's reference
  // exponent is fixed at the first call from the gradient's largest value.
  // Elements are independent: `threads` share them without changing a bit.
  void Step(std::span<int32_t> master, const GradientView& gradient, const LearningRates& lr, int threads = 1);
  int64_t steps() const { return steps_; }
  int64_t state_bytes() const { return static_cast<int64_t>((m_.size() + v_.size()) * sizeof(int64_t)); }

 private:
  bool started_ = false;
  int reference_exp_ = 0;
  int64_t steps_ = 0;
  int64_t beta1_power_q30_ = int64_t{1} << 30;
  int64_t beta2_power_q30_ = int64_t{1} << 30;
  std::vector<int64_t> m_;  // exponent reference_exp_ - 16
  std::vector<int64_t> v_;  // exponent 2 * reference_exp_
};

}  // namespace nanotune::quant
