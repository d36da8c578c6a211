#pragma once
// How the command line shows the candidate check (core/train/candidate_check.h):
// `finetune`, `check` and `demo` print the same lines.

#include <string>

#include "core/train/candidate_check.h"

namespace nanotune::apps {

// `finetune` exits with this when the check refused the candidate and nothing was
// written (1 is an error, 0 a written model).
inline constexpr int kCandidateRefusedExit = 3;

// The verdict and, when there was evidence, a table of the two models' errors and the
// drop with its bounds per output, each line prefixed by `indent`.
void PrintCandidateCheck(const train::CandidateCheck& check, const std::string& indent = "");

}  // namespace nanotune::apps
