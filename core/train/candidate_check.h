#pragma once
// The check a fine-tuned candidate must pass before it replaces the live model: is it
// better on held-back frames of the collection, ones it never trained on, by evidence
// that the fine-tune did not itself optimise?
//
//   1. every parameter finite;
//   2. evidence, in this order of preference:
//      labels   held-back frames with a pose label (motion capture, or the pose the
//               operator stated for a stretch, carried by the odometry): the MAE drop
//               (current - candidate) per frame;
//      pairs    without labels, state-consistency pairs of held-back frames (eq. 3,
//               the subject assumed still: inside stated stretches or still runs when
//               those are known, else every pair): the residual drop per pair;
//   3. a paired circular block bootstrap (core/data/paired_bootstrap.h) of those drops:
//      the mean drop's one-sided `level` lower bound must be above 0, and no output
//      (x, y, z, phi) may be worse beyond its own bound (its drop's upper bound < 0,
//      at level 1 - (1 - level) / 4 so that the four together err at 1 - level);
//   4. no output collapsed: its predictions' spread below `min_output_spread_ratio` of
//      the labels' spread and below half the current model's (an output that stopped
//      varying, not one that never did); without labels, below `min_output_spread_ratio`
//      of the current model's.
// Too little evidence is a refusal that says what is missing, never an exception.

#include <array>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/data/flight.h"
#include "core/data/paired_bootstrap.h"
#include "core/nn/model.h"

namespace nanotune::train {

struct CandidateCheckOptions {
  double dt_s = 2.0;             // state-consistency pairs: preferred dt (shorter ones tried when none fit)
  double min_dt_s = 0.5;         // the shortest dt tried
  int min_labelled_frames = 32;  // labelled held-back frames for the label test
  int min_pairs = 32;            // held-back pairs for the residual test
  double level = 0.90;           // one-sided bootstrap bounds
  int resamples = 2000;
  // Errors stay correlated over about one behaviour of the subject (a pause, a turn:
  // the simulator's last 1-4 s), so the bootstrap resamples blocks that long.
  double correlation_s = 4.0;
  double min_output_spread_ratio = 0.25;  // the collapse guard (core/data/metrics.h)
  uint64_t seed = 0;
  int threads = 2;
};

enum class CheckEvidence { kNone, kLabels, kPairs };
const char* ToString(CheckEvidence evidence);

// One quantity's paired drop (current - candidate: > 0 means the candidate is better).
struct CheckEffect {
  double current = 0.0;    // the current model's mean error
  double candidate = 0.0;  // the candidate's
  data::BootstrapBound drop;
};

struct CandidateCheck {
  bool passed = false;
  bool finite = false;
  bool degenerate = false;            // some output collapsed
  CheckEvidence evidence = CheckEvidence::kNone;
  int held_back_frames = 0;
  int labelled_frames = 0;            // labelled held-back frames (used when evidence == kLabels)
  int pairs = 0;                      // held-back pairs (used when evidence == kPairs)
  double dt_s = 0.0;                  // their dt
  int block = 1;                      // bootstrap block length, items
  CheckEffect mean;                   // over the four outputs
  std::array<CheckEffect, 4> outputs;
  std::array<double, 4> spread_ratio{};
  std::string message;                // one line: the verdict, the evidence, or what is missing

  // The mean error (MAE on labels, or residual on pairs) of each model.
  double current_error() const { return mean.current; }
  double candidate_error() const { return mean.candidate; }
};

// A collection split for a checked fine-tune: the frames in time order, the first
// (1 - fraction) to train on and the last `fraction` held back for the check (the
// future of the flight, as the rest of a mission would be).
struct HoldBackSplit {
  std::vector<int> train;
  std::vector<int> held_back;
};
// Throws std::invalid_argument when fraction is not in (0, 1) or either part would
// have fewer than 2 frames, naming the counts.
HoldBackSplit SplitHoldBack(std::span<const int> frames, double fraction);

// Throws std::invalid_argument only for bad options or frame indices; everything about
// the evidence is in the result.
CandidateCheck CheckCandidate(const nn::Model& current, const nn::Model& candidate, const data::Flight& flight,
                              std::span<const int> held_back, const CandidateCheckOptions& options = {});

// The evidence as JSON (the daemon's answer payload, `nanotune check --json`):
// passed, evidence, frames, pairs, dt, block, and per quantity (mean, x, y, z, phi)
// the two models' errors and the drop with its bounds.
nlohmann::json ToJson(const CandidateCheck& check);

}  // namespace nanotune::train
