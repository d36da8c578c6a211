#pragma once
// `method: auto`: fine-tune with each of a few methods on the same frames and keep the
// candidate the check (core/train/candidate_check.h) prefers. Which method pays depends
// on the collection (how far the live model is off, how much of the set is labelled,
// how the subject moves), and the held-back evidence is there to say.
//
// Each candidate is checked at the level 1 - (1 - level) / methods (Bonferroni), so the
// chance that a candidate no better than the live model passes stays at most 1 - level
// over all the tries, as for one method. Of the candidates that pass, the one with the
// largest mean drop is chosen; when none passes, the one with the largest lower bound
// is reported, refused.

#include <array>
#include <functional>
#include <span>
#include <utility>
#include <vector>

#include "core/data/flight.h"
#include "core/nn/finetune_mode.h"
#include "core/nn/model.h"
#include "core/train/candidate_check.h"
#include "core/train/finetune.h"

namespace nanotune::train {

// The methods `auto` tries, in order: the two that train few parameters (the paper's
// choice for the drone's memory) and the one that trains all.
inline constexpr std::array<nn::FineTuneMode, 3> kAutoMethods = {
    nn::FineTuneMode::kBatchNormOnly, nn::FineTuneMode::kBiasAndLastLayer, nn::FineTuneMode::kAll};

struct MethodTrial {
  nn::FineTuneMode method = nn::FineTuneMode::kAll;
  FineTuneReport report;
  CandidateCheck check;
};

struct MethodChoice {
  std::vector<MethodTrial> trials;  // in the order tried
  size_t chosen = 0;                // index into trials
  nn::Model model;                  // the chosen candidate
  const MethodTrial& best() const { return trials[chosen]; }
};

// Fine-tunes one candidate with `method` (float or integer, as the caller does it).
using TrainWithMethod = std::function<std::pair<nn::Model, FineTuneReport>(nn::FineTuneMode method)>;

// Throws std::invalid_argument for no methods, and what `train` or CheckCandidate throw.
MethodChoice ChooseMethod(const nn::Model& current, const data::Flight& flight, std::span<const int> held_back,
                          std::span<const nn::FineTuneMode> methods, const TrainWithMethod& train,
                          const CandidateCheckOptions& options);

}  // namespace nanotune::train
