#include "core/train/method_choice.h"

#include <cstdio>
#include <stdexcept>
#include <string>

namespace nanotune::train {

std::string MethodTrial::Name() const {
  std::string name(nn::ToString(method));
  if (blend != 1.0) {
    char share[32];
    std::snprintf(share, sizeof share, ", blend %g", blend);
    name += share;
  }
  return name;
}

MethodChoice ChooseMethod(const nn::Model& current, const data::Flight& flight, std::span<const int> held_back,
                          std::span<const nn::FineTuneMode> methods, const TrainWithMethod& train,
                          const CandidateCheckOptions& options, std::span<const double> blends) {
  if (methods.empty()) throw std::invalid_argument("method auto: no methods to try");
  if (blends.empty()) throw std::invalid_argument("method auto: no blends to check");
  for (const double blend : blends) {
    if (!(blend > 0.0 && blend <= 1.0)) {
      throw std::invalid_argument("method auto: a blend must be in (0, 1], got " + std::to_string(blend));
    }
  }
  CandidateCheckOptions each = options;
  each.level = 1.0 - (1.0 - options.level) / static_cast<double>(methods.size() * blends.size());
  MethodChoice choice;
  std::vector<nn::Model> models;
  for (const nn::FineTuneMode method : methods) {
    const auto [trained, report] = train(method);
    for (const double blend : blends) {
      nn::Model model = blend == 1.0 ? trained : nn::BlendModels(current, trained, blend);
      MethodTrial trial{method, blend, report, CheckCandidate(current, model, flight, held_back, each)};
      trial.check.message = trial.Name() + ": " + trial.check.message;
      choice.trials.push_back(std::move(trial));
      models.push_back(std::move(model));
    }
  }
  // Passed before refused; then the larger mean drop (passed) or lower bound (refused).
  const auto better = [](const MethodTrial& a, const MethodTrial& b) {
    if (a.check.passed != b.check.passed) return a.check.passed;
    return a.check.passed ? a.check.mean.drop.mean > b.check.mean.drop.mean
                          : a.check.mean.drop.lower > b.check.mean.drop.lower;
  };
  for (size_t k = 1; k < choice.trials.size(); ++k) {
    if (better(choice.trials[k], choice.trials[choice.chosen])) choice.chosen = k;
  }
  choice.model = std::move(models[choice.chosen]);
  return choice;
}

}  // namespace nanotune::train
