#pragma once
// The check a fine-tuned model must pass before it may go live, on collected frames
// held back from its training: (1) every parameter finite, (2) not degenerate
// (core/data/metrics.h's guard: the spread of its predictions against the labels'
// spread, or against the current model's predictions when the frames have no
// labels), (3) a state-consistency residual against the onboard odometry (eq. 3,
// subject-still pairs about dt apart) strictly lower than the current model's on the
// same pairs.

#include <span>
#include <string>

#include "core/data/flight.h"
#include "core/nn/model.h"

namespace nanotune::services {

struct CandidateCheck {
  bool passed = false;
  bool finite = false;
  bool degenerate = false;
  int pairs = 0;
  double current_residual = 0.0;    // mean L1 per output over the pairs
  double candidate_residual = 0.0;
  std::string message;              // one line: the verdict and the numbers
};

// Throws std::invalid_argument when the held-back frames give no pair at dt_s.
CandidateCheck CheckCandidate(const nn::Model& current, const nn::Model& candidate, const data::Flight& flight,
                              std::span<const int> held_back, double dt_s, int threads);

}  // namespace nanotune::services
