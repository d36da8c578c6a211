#include "core/train/method_choice.h"

#include <stdexcept>
#include <string>

namespace nanotune::train {

MethodChoice ChooseMethod(const nn::Model& current, const data::Flight& flight, std::span<const int> held_back,
                          std::span<const nn::FineTuneMode> methods, const TrainWithMethod& train,
                          const CandidateCheckOptions& options) {
  if (methods.empty()) throw std::invalid_argument("method auto: no methods to try");
  CandidateCheckOptions each = options;
  each.level = 1.0 - (1.0 - options.level) / static_cast<double>(methods.size());
  MethodChoice choice;
  std::vector<nn::Model> models;
  for (const nn::FineTuneMode method : methods) {
    auto [model, report] = train(method);
    MethodTrial trial{method, std::move(report), CheckCandidate(current, model, flight, held_back, each)};
    trial.check.message = std::string(nn::ToString(method)) + ": " + trial.check.message;
    choice.trials.push_back(std::move(trial));
    models.push_back(std::move(model));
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
