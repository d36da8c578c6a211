#include "services/model_check.h"

#include <map>
#include <sstream>

#include "core/data/acquisition.h"
#include "core/data/label_setup.h"
#include "core/data/metrics.h"
#include "core/geometry/state_consistency.h"
#include "core/nn/network.h"
#include "core/train/finetune.h"
#include "services/model_store.h"

namespace nanotune::services {
namespace {

double MeanResidual(const std::vector<geometry::Pose4d>& predictions, const std::map<int, int>& row_of,
                    const std::vector<geometry::PosePair>& flight_pairs) {
  std::vector<geometry::PosePair> pairs = flight_pairs;
  for (auto& pair : pairs) {
    pair.i = row_of.at(pair.i);
    pair.j = row_of.at(pair.j);
  }
  return geometry::CheckTrajectoryConsistency(geometry::ToRows(predictions), pairs).mean_l1 / 4.0;
}

}  // namespace

CandidateCheck CheckCandidate(const nn::Model& current, const nn::Model& candidate, const data::Flight& flight,
                              std::span<const int> held_back, double dt_s, int threads) {
  CandidateCheck check;
  check.finite = AllParametersFinite(candidate);
  if (!check.finite) {
    check.message = "rejected: the fine-tuned model has non-finite parameters";
    return check;
  }
  bool have_subject = true, have_labels = true;
  for (int k : held_back) {
    have_subject = have_subject && flight.samples[k].subject_truth.has_value();
    have_labels = have_labels && flight.samples[k].label.has_value();
  }
  std::vector<int> still(held_back.begin(), held_back.end());
  if (have_subject) still = data::SubjectStillFrames(flight, held_back);
  const std::vector<data::FrameIndexPair> index_pairs = data::PairsAtDelta(flight, still, still, dt_s);
  const std::vector<geometry::PosePair> pairs = data::PosePairsFromFlight(
      flight, index_pairs, data::DroneMotionSource::kOdometry, data::SubjectMotionSource::kAssumedStill);
  check.pairs = static_cast<int>(pairs.size());

  std::map<int, int> row_of;
  for (size_t r = 0; r < held_back.size(); ++r) row_of[held_back[r]] = static_cast<int>(r);
  nn::Network current_net(current), candidate_net(candidate);
  current_net.set_threads(threads);
  candidate_net.set_threads(threads);
  const auto current_predictions = train::PredictFrames(current_net, flight, held_back);
  const auto candidate_predictions = train::PredictFrames(candidate_net, flight, held_back);
  check.current_residual = MeanResidual(current_predictions, row_of, pairs);
  check.candidate_residual = MeanResidual(candidate_predictions, row_of, pairs);

  std::vector<geometry::Pose4d> reference = current_predictions;
  if (have_labels) {
    reference.clear();
    for (int k : held_back) reference.push_back(*flight.samples[k].label);
  }
  std::string degeneration;
  try {
    const data::DegenerationVerdict verdict = data::CheckDegeneration(candidate_predictions, reference);
    check.degenerate = verdict.degenerate;
    degeneration = verdict.message;
  } catch (const std::invalid_argument& e) {
    degeneration = std::string("guard not applicable: ") + e.what();
  }
  check.passed = !check.degenerate && check.candidate_residual < check.current_residual;
  std::ostringstream message;
  message << (check.passed ? "passed" : "rejected") << ": residual " << check.candidate_residual << " vs "
          << check.current_residual << " (current) on " << check.pairs << " held-back pairs at dt " << dt_s
          << " s; " << (check.degenerate ? "degenerate" : "not degenerate") << " against "
          << (have_labels ? "labels" : "the current model") << " (" << degeneration << ")";
  check.message = message.str();
  return check;
}

}  // namespace nanotune::services
