#pragma once
// `method: auto`: fine-tune with each of a few methods on the same frames and keep the
// candidate the check (core/train/candidate_check.h) prefers. Which method pays depends
// on the collection (how far the live model is off, how much of the set is labelled,
// how the subject moves), and the held-back evidence is there to say.
//
// Each trained model gives more than one candidate: itself and blends of it with the
// live model in weight space (kAutoBlends). Every candidate is checked at the level
// 1 - (1 - level) / candidates (Bonferroni), so the chance that a candidate no better
// than the live model passes stays at most 1 - level over all the tries, as for one.
// Of the candidates that pass, the one with the largest mean drop is chosen; when none
// passes, the one with the largest lower bound is reported, refused.

#include <array>
#include <functional>
#include <span>
#include <string>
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

// The share of each trained model's change that a candidate keeps: 1 is the trained
// model, 0.5 the point halfway back to the live model. Interpolating fine-tuned and start
// weights (Wortsman et al., "Robust fine-tuning of zero-shot models", CVPR 2022) keeps
// much of the gain where the fine-tune generalises and much of the start's accuracy
// where it fits its few labels too closely, as a collection's still runs often make it
// do; the held-back frames say which (docs/results/self-supervision/README.md).
inline constexpr std::array<double, 2> kAutoBlends = {1.0, 0.5};
// The trained model alone, no blend: one named method checked as it was trained.
inline constexpr std::array<double, 1> kTrainedOnly = {1.0};

struct MethodTrial {
  nn::FineTuneMode method = nn::FineTuneMode::kAll;
  double blend = 1.0;  // the share of the trained change kept (kAutoBlends)
  FineTuneReport report;
  CandidateCheck check;
  // "bn", or "bn, blend 0.5" for a blend.
  std::string Name() const;
};

struct MethodChoice {
  std::vector<MethodTrial> trials;  // in the order tried
  size_t chosen = 0;                // index into trials
  nn::Model model;                  // the chosen candidate
  const MethodTrial& best() const { return trials[chosen]; }
};

// Fine-tunes one candidate with `method` (float or integer, as the caller does it).
using TrainWithMethod = std::function<std::pair<nn::Model, FineTuneReport>(nn::FineTuneMode method)>;

// Trains each of `methods` once and checks each of its `blends` (shares in (0, 1]) with
// `current`. Throws std::invalid_argument for no methods or blends, a share outside
// (0, 1], and what `train` or CheckCandidate throw.
MethodChoice ChooseMethod(const nn::Model& current, const data::Flight& flight, std::span<const int> held_back,
                          std::span<const nn::FineTuneMode> methods, const TrainWithMethod& train,
                          const CandidateCheckOptions& options, std::span<const double> blends = kAutoBlends);

}  // namespace nanotune::train
