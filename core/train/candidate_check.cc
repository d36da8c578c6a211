#include "core/train/candidate_check.h"

#include <algorithm>
#include <cmath>
#include <optional>
#include <sstream>
#include <stdexcept>

#include "core/data/acquisition.h"
#include "core/data/label_setup.h"
#include "core/data/metrics.h"
#include "core/geometry/state_consistency.h"
#include "core/nn/network.h"
#include "core/train/finetune.h"

namespace nanotune::train {
namespace {

using geometry::Pose4d;

// |a - b| per output (phi on the circle).
Eigen::Vector4d AbsoluteError(const Pose4d& a, const Pose4d& b) {
  return geometry::PoseDifference(a, b).cwiseAbs();
}

// Rows: items; columns: the mean over outputs, then x, y, z, phi.
Eigen::MatrixXd WithMeanColumn(const Eigen::Matrix<double, Eigen::Dynamic, 4>& per_output) {
  Eigen::MatrixXd out(per_output.rows(), 5);
  out.col(0) = per_output.rowwise().mean();
  out.rightCols(4) = per_output;
  return out;
}

// The mean's bounds at `bootstrap.level`; each output's at the level that keeps the
// chance of calling any of the four worse by accident at 1 - level (Bonferroni: a
// candidate equal in every output would otherwise be refused about a third of the
// time at 90%). Both from the same resamples (same seed).
void FillEffects(const Eigen::MatrixXd& current, const Eigen::MatrixXd& candidate,
                 const data::BootstrapOptions& bootstrap, CandidateCheck* check) {
  const Eigen::MatrixXd drops = current - candidate;
  const std::vector<data::BootstrapBound> mean_bounds = data::PairedBlockBootstrap(drops, bootstrap);
  data::BootstrapOptions per_output = bootstrap;
  per_output.level = 1.0 - (1.0 - bootstrap.level) / 4.0;
  const std::vector<data::BootstrapBound> output_bounds = data::PairedBlockBootstrap(drops, per_output);
  const auto effect = [&](int column, const std::vector<data::BootstrapBound>& bounds) {
    return CheckEffect{current.col(column).mean(), candidate.col(column).mean(), bounds[column]};
  };
  check->mean = effect(0, mean_bounds);
  for (int k = 0; k < 4; ++k) check->outputs[k] = effect(k + 1, output_bounds);
}

// The held-back frames' pose labels as task targets (flight indices): motion capture's,
// else the operator's stated hold carried by the odometry.
std::vector<geometry::TaskTarget> HeldBackTargets(const data::Flight& flight, std::span<const int> held_back) {
  const std::vector<int> held = data::HeldFrames(flight, held_back);
  std::vector<geometry::TaskTarget> targets;
  for (int k : held_back) {
    if (flight.samples[k].label) {
      targets.push_back({k, *flight.samples[k].label});
    } else if (std::binary_search(held.begin(), held.end(), k)) {
      targets.push_back(data::HoldTargets(flight, std::vector<int>{k})[0]);
    }
  }
  return targets;
}

// Pairs of held-back frames over which the subject is known to be still (or, when the
// flight knows nothing of its motion, assumed to be), at the longest dt from
// options.dt_s down to options.min_dt_s (halving) that gives options.min_pairs, else
// at the dt that gives the most.
std::vector<data::FrameIndexPair> HeldBackPairs(const data::Flight& flight, std::span<const int> held_back,
                                                const CandidateCheckOptions& options, bool* still_known,
                                                double* dt_used) {
  std::optional<std::vector<data::FrameRun>> runs = data::KnownStillRuns(flight);
  *still_known = runs.has_value();
  if (!runs) runs = std::vector<data::FrameRun>{{0, static_cast<int>(flight.samples.size())}};
  std::vector<data::FrameIndexPair> best;
  *dt_used = options.dt_s;
  for (double dt = options.dt_s; dt >= options.min_dt_s - 1e-9; dt /= 2) {
    std::vector<data::FrameIndexPair> pairs = data::PairsWithinRuns(flight, held_back, held_back, *runs, dt);
    if (pairs.size() > best.size()) {
      best = std::move(pairs);
      *dt_used = dt;
    }
    if (static_cast<int>(best.size()) >= options.min_pairs) break;
  }
  return best;
}

double MedianInterval(const data::Flight& flight, std::span<const int> frames) {
  std::vector<double> gaps;
  for (size_t k = 1; k < frames.size(); ++k) {
    gaps.push_back((flight.samples[frames[k]].utime - flight.samples[frames[k - 1]].utime) * 1e-6);
  }
  if (gaps.empty()) return 0.0;
  std::nth_element(gaps.begin(), gaps.begin() + gaps.size() / 2, gaps.end());
  return gaps[gaps.size() / 2];
}

std::string Fixed(double value, int digits = 4) {
  std::ostringstream out;
  out.setf(std::ios::fixed);
  out.precision(digits);
  out << value;
  return out.str();
}

std::string EffectText(const CandidateCheck& check) {
  std::ostringstream out;
  const char* what = check.evidence == CheckEvidence::kLabels ? "MAE" : "residual";
  out << what << " " << Fixed(check.candidate_error()) << " vs " << Fixed(check.current_error())
      << " (current), drop " << Fixed(check.mean.drop.mean) << " [" << Fixed(check.mean.drop.lower) << ", "
      << Fixed(check.mean.drop.upper) << "]";
  out << "; per output";
  for (int k = 0; k < 4; ++k) {
    out << " " << data::kOutputNames[k] << " " << Fixed(check.outputs[k].drop.mean) << " ["
        << Fixed(check.outputs[k].drop.lower) << ", " << Fixed(check.outputs[k].drop.upper) << "]";
  }
  return out.str();
}

}  // namespace

const char* ToString(CheckEvidence evidence) {
  switch (evidence) {
    case CheckEvidence::kNone: return "none";
    case CheckEvidence::kLabels: return "labels";
    case CheckEvidence::kPairs: return "pairs";
  }
  return "?";
}

HoldBackSplit SplitHoldBack(std::span<const int> frames, double fraction) {
  if (!(fraction > 0.0 && fraction < 1.0)) {
    throw std::invalid_argument("the held-back fraction must be in (0, 1), got " + std::to_string(fraction));
  }
  const int n = static_cast<int>(frames.size());
  const int held = static_cast<int>(std::lround(n * fraction));
  if (held < 2 || n - held < 2) {
    throw std::invalid_argument(std::to_string(n) + " frames are too few to fine-tune on some and hold back " +
                                std::to_string(fraction) + " of them for the check");
  }
  HoldBackSplit split;
  split.train.assign(frames.begin(), frames.end() - held);
  split.held_back.assign(frames.end() - held, frames.end());
  return split;
}

CandidateCheck CheckCandidate(const nn::Model& current, const nn::Model& candidate, const data::Flight& flight,
                              std::span<const int> held_back, const CandidateCheckOptions& options) {
  if (options.min_labelled_frames < 2 || options.min_pairs < 2) {
    throw std::invalid_argument("candidate check: min_labelled_frames and min_pairs must be >= 2");
  }
  if (!(options.dt_s > 0) || !(options.min_dt_s > 0) || options.min_dt_s > options.dt_s) {
    throw std::invalid_argument("candidate check: need 0 < min_dt_s <= dt_s, got " + std::to_string(options.min_dt_s) +
                                " and " + std::to_string(options.dt_s));
  }
  for (int k : held_back) {
    if (k < 0 || k >= static_cast<int>(flight.samples.size())) {
      throw std::invalid_argument("candidate check: held-back frame " + std::to_string(k) + " is not in the flight");
    }
  }
  CandidateCheck check;
  check.held_back_frames = static_cast<int>(held_back.size());
  check.finite = nn::AllParametersFinite(candidate);
  if (!check.finite) {
    check.message = "refused: the fine-tuned model has non-finite parameters";
    return check;
  }

  const std::vector<geometry::TaskTarget> targets = HeldBackTargets(flight, held_back);
  check.labelled_frames = static_cast<int>(targets.size());
  bool still_known = false;
  std::vector<data::FrameIndexPair> index_pairs;
  if (check.labelled_frames < options.min_labelled_frames) {
    index_pairs = HeldBackPairs(flight, held_back, options, &still_known, &check.dt_s);
    check.pairs = static_cast<int>(index_pairs.size());
  }
  if (check.labelled_frames >= options.min_labelled_frames) {
    check.evidence = CheckEvidence::kLabels;
  } else if (check.pairs >= options.min_pairs) {
    check.evidence = CheckEvidence::kPairs;
  } else {
    std::ostringstream message;
    message << "refused: not enough held-back evidence: needs " << options.min_labelled_frames
            << " labelled frames or " << options.min_pairs << " " << (still_known ? "still " : "") << "pairs at dt "
            << Fixed(options.min_dt_s, 2) << "-" << Fixed(options.dt_s, 2) << " s among the "
            << check.held_back_frames << " held-back frames, has " << check.labelled_frames << " and "
            << check.pairs;
    check.message = message.str();
    return check;
  }

  // The frames the two models must predict.
  std::vector<int> frames;
  if (check.evidence == CheckEvidence::kLabels) {
    for (const auto& t : targets) frames.push_back(t.frame);
  } else {
    for (const auto& p : index_pairs) frames.insert(frames.end(), {p.i, p.j});
    std::sort(frames.begin(), frames.end());
    frames.erase(std::unique(frames.begin(), frames.end()), frames.end());
  }
  nn::Network current_net(current), candidate_net(candidate);
  current_net.set_threads(options.threads);
  candidate_net.set_threads(options.threads);
  const std::vector<Pose4d> current_poses = PredictFrames(current_net, flight, frames);
  const std::vector<Pose4d> candidate_poses = PredictFrames(candidate_net, flight, frames);
  if (FirstNonFinitePose(candidate_poses) >= 0) {
    check.message = "refused: the fine-tuned model predicts a non-finite pose on a held-back frame";
    return check;
  }

  const int items = check.evidence == CheckEvidence::kLabels ? check.labelled_frames : check.pairs;
  Eigen::Matrix<double, Eigen::Dynamic, 4> current_error(items, 4), candidate_error(items, 4);
  std::vector<int> first_frames(items);
  if (check.evidence == CheckEvidence::kLabels) {
    for (int r = 0; r < items; ++r) {
      current_error.row(r) = AbsoluteError(current_poses[r], targets[r].target).transpose();
      candidate_error.row(r) = AbsoluteError(candidate_poses[r], targets[r].target).transpose();
      first_frames[r] = targets[r].frame;
    }
  } else {
    const std::vector<geometry::PosePair> pairs = data::PosePairsFromFlight(
        flight, index_pairs, data::DroneMotionSource::kOdometry, data::SubjectMotionSource::kAssumedStill);
    const auto row_of = [&](int frame) {
      return static_cast<int>(std::lower_bound(frames.begin(), frames.end(), frame) - frames.begin());
    };
    for (int r = 0; r < items; ++r) {
      const geometry::PosePair& p = pairs[r];
      const int i = row_of(p.i), j = row_of(p.j);
      current_error.row(r) = geometry::EvaluateStateConsistency(current_poses[i], current_poses[j], p.odometry_ij)
                                 .residual.cwiseAbs().transpose();
      candidate_error.row(r) =
          geometry::EvaluateStateConsistency(candidate_poses[i], candidate_poses[j], p.odometry_ij)
              .residual.cwiseAbs().transpose();
      first_frames[r] = p.i;
    }
  }
  const double interval = MedianInterval(flight, first_frames);
  check.block = data::BlockLengthFor(options.correlation_s, interval, items);
  FillEffects(WithMeanColumn(current_error), WithMeanColumn(candidate_error),
              {.resamples = options.resamples, .level = options.level, .block = check.block, .seed = options.seed},
              &check);

  // The collapse guard: against the labels and the current model, or without labels
  // against the current model alone.
  std::string guard;
  try {
    const data::DegenerationOptions guard_options{.min_mean_spread_ratio = options.min_output_spread_ratio,
                                                  .min_output_spread_ratio = options.min_output_spread_ratio};
    const data::DegenerationVerdict against_current =
        data::CheckDegeneration(candidate_poses, current_poses, guard_options);
    data::DegenerationVerdict verdict = against_current;
    if (check.evidence == CheckEvidence::kLabels) {
      std::vector<Pose4d> labels;
      for (const auto& t : targets) labels.push_back(t.target);
      verdict = data::CheckDegeneration(candidate_poses, labels, guard_options);
      for (int k = 0; k < 4; ++k) verdict.collapsed[k] = verdict.collapsed[k] && against_current.spread_ratio[k] < 0.5;
    }
    check.spread_ratio = verdict.spread_ratio;
    for (int k = 0; k < 4; ++k) {
      if (verdict.collapsed[k]) {
        check.degenerate = true;
        guard += std::string(guard.empty() ? "" : ", ") + data::kOutputNames[k];
      }
    }
  } catch (const std::invalid_argument&) {
    // A reference output that does not vary (a subject standing still for the whole
    // held-back part, or a current model that predicts a constant) cannot tell a
    // collapse: the bootstrap test still decides.
  }

  std::string worse;
  for (int k = 0; k < 4; ++k) {
    if (check.outputs[k].drop.upper < 0.0) worse += std::string(worse.empty() ? "" : ", ") + data::kOutputNames[k];
  }
  const bool better = check.mean.drop.lower > 0.0;
  check.passed = better && worse.empty() && !check.degenerate;

  std::ostringstream message;
  message << (check.passed ? "passed" : "refused") << ": ";
  if (check.degenerate) message << "output " << guard << " collapsed; ";
  if (!worse.empty()) message << "output " << worse << " worse beyond its bound; ";
  if (!better) message << "no significant improvement; ";
  message << (check.evidence == CheckEvidence::kLabels
                  ? std::to_string(items) + " labelled held-back frames"
                  : std::to_string(items) + " held-back " + (still_known ? "still " : "") + "pairs at dt " +
                        Fixed(check.dt_s, 2) + " s")
          << ", " << EffectText(check) << " (" << Fixed(100 * options.level, 1) << "% bounds, outputs "
          << Fixed(100 * (1.0 - (1.0 - options.level) / 4.0), 1) << "%, blocks of " << check.block << ")";
  check.message = message.str();
  return check;
}

nlohmann::json ToJson(const CandidateCheck& check) {
  const auto effect = [](const CheckEffect& e) {
    return nlohmann::json{{"current", e.current}, {"candidate", e.candidate}, {"drop", e.drop.mean},
                          {"drop_lower", e.drop.lower}, {"drop_upper", e.drop.upper}};
  };
  nlohmann::json out = {{"passed", check.passed},
                        {"finite", check.finite},
                        {"degenerate", check.degenerate},
                        {"evidence", ToString(check.evidence)},
                        {"held_back_frames", check.held_back_frames},
                        {"labelled_frames", check.labelled_frames},
                        {"pairs", check.pairs},
                        {"dt_s", check.dt_s},
                        {"block", check.block},
                        {"message", check.message}};
  if (check.evidence != CheckEvidence::kNone) {
    out["effect"]["mean"] = effect(check.mean);
    for (int k = 0; k < 4; ++k) {
      out["effect"][data::kOutputNames[k]] = effect(check.outputs[k]);
      out["spread_ratio"][data::kOutputNames[k]] = check.spread_ratio[k];
    }
  }
  return out;
}

}  // namespace nanotune::train
