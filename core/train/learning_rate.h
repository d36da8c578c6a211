#pragma once
// The one rule for a learning rate, shared by every command that takes one (finetune,
// compare, pretrain, experiment's sweep) and by the daemon's finetune arguments (through
// CheckFineTuneOptions). A rate is a finite number from 1e-8 to 1: the optimizers step
// in float, where anything below about 1.2e-38 becomes 0 (`--lr 1e-300` trained nothing
// and wrote the start model back with exit 0), and far below 1e-8 an Adam step of
// lr * m / (sqrt(v) + eps) is lost against a float weight's rounding anyway.

#include <cmath>

namespace nanotune::train {

inline constexpr double kMinLearningRate = 1e-8;
inline constexpr double kMaxLearningRate = 1.0;
// The rule as the error messages state it.
inline constexpr const char* kLearningRateRule = "a learning rate from 1e-8 to 1";

inline bool IsValidLearningRate(double lr) {
  return std::isfinite(lr) && lr >= kMinLearningRate && lr <= kMaxLearningRate;
}

}  // namespace nanotune::train
