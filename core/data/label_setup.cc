#include "core/data/label_setup.h"

#include "core/data/metrics.h"

#include <algorithm>
#include <array>
#include <cmath>
#include <stdexcept>

namespace nanotune::data {
namespace {

using D = DroneMotionSource;
using S = SubjectMotionSource;

constexpr std::array<LabelSetupSpec, 7> kSpecs = {{
    {LabelSetup::kIdeal, "ideal", "t(a)",
     "task loss on every frame with motion-capture labels (the ideal upper bound)", true, 0,
     false, 0, D::kTruth, S::kTruth},
    {LabelSetup::kScPerfect, "sc-perfect", "sc(a, dD, dH)",
     "state consistency on all frames, perfect drone and subject odometry", false, 0, true, 0,
     D::kTruth, S::kTruth},
    {LabelSetup::kScNoisy, "sc-noisy", "sc(a, dD~, dH)",
     "state consistency on all frames, noisy onboard odometry, perfect subject odometry", false,
     0, true, 0, D::kOdometry, S::kTruth},
    {LabelSetup::kScUnknown, "sc-unknown", "sc(a, dD~, H?)",
     "state consistency on all frames, noisy onboard odometry, subject assumed still", false, 0,
     true, 0, D::kOdometry, S::kAssumedStill},
    {LabelSetup::kScUnknownPerfect, "sc-unknown-perfect", "sc(a, dD, H?)",
     "state consistency on all frames, perfect drone odometry, subject assumed still", false, 0,
     true, 0, D::kTruth, S::kAssumedStill},
    {LabelSetup::kT32Sc, "t32+sc", "t(s32) + sc(a, dD~, H?)",
     "task loss on 32 subject-still frames + state consistency on all frames (noisy "
     "odometry, subject assumed still)",
     false, 32, true, 0, D::kOdometry, S::kAssumedStill},
    {LabelSetup::kT32Sc128, "t32+sc128", "t(s32) + sc(s128, dD~, H?)",
     "task loss on 32 subject-still frames + state consistency from 128 subject-still "
     "frames (noisy odometry, subject assumed still)",
     false, 32, true, 128, D::kOdometry, S::kAssumedStill},
}};

}  // namespace

std::span<const LabelSetupSpec> AllLabelSetups() { return kSpecs; }

const LabelSetupSpec& Spec(LabelSetup setup) {
  for (const LabelSetupSpec& spec : kSpecs) {
    if (spec.setup == setup) return spec;
  }
  throw std::invalid_argument("unknown LabelSetup value " +
                              std::to_string(static_cast<int>(setup)));
}

std::string ToString(LabelSetup setup) { return Spec(setup).name; }

std::string ValidLabelSetupNames() {
  std::string names;
  for (const LabelSetupSpec& spec : kSpecs) {
    if (!names.empty()) names += ", ";
    names += spec.name;
  }
  return names;
}

LabelSetup ParseLabelSetup(std::string_view name) {
  for (const LabelSetupSpec& spec : kSpecs) {
    if (name == spec.name) return spec.setup;
  }
  throw std::invalid_argument("unknown label setup '" + std::string(name) +
                              "'; valid setups: " + ValidLabelSetupNames());
}

void CheckFlightSupports(const Flight& flight, std::span<const int> frames, LabelSetup setup) {
  const LabelSetupSpec& spec = Spec(setup);
  const auto fail = [&](int frame, const char* channel, const char* use) {
    throw std::invalid_argument("label setup " + std::string(spec.name) + " needs " + channel +
                                " (" + use + ") but frame " + std::to_string(frame) +
                                " of flight '" + flight.name + "' has none");
  };
  // The holds give the t32 setups their still frames and labels; labels on every frame
  // or the subject's motion they do not give.
  const bool held = spec.task_still_count > 0 && !spec.task_all && !HeldFrames(flight, frames).empty() &&
                    !(spec.state_consistency && spec.subject_motion == SubjectMotionSource::kTruth);
  for (const int frame : frames) {
    const Sample& s = flight.samples.at(frame);
    if (spec.NeedsLabels() && !held && !s.label) fail(frame, "labels", "task-loss targets");
    if (spec.NeedsDroneTruth() && !s.drone_truth) {
      fail(frame, "drone motion capture", "perfect drone odometry");
    }
    if (spec.NeedsSubjectTruth() && !held && !s.subject_truth) {
      fail(frame, "subject motion capture", "subject motion or subject-still frames");
    }
  }
}

std::vector<geometry::PosePair> PosePairsFromFlight(const Flight& flight,
                                                    std::span<const FrameIndexPair> pairs,
                                                    DroneMotionSource drone_motion,
                                                    SubjectMotionSource subject_motion) {
  std::vector<geometry::PosePair> out;
  out.reserve(pairs.size());
  for (const FrameIndexPair& p : pairs) {
    const Sample& a = flight.samples.at(p.i);
    const Sample& b = flight.samples.at(p.j);
    geometry::PosePair pair{p.i, p.j, {}, geometry::Pose4d::Identity()};
    if (drone_motion == DroneMotionSource::kTruth) {
      if (!a.drone_truth || !b.drone_truth) {
        throw std::invalid_argument("pair (" + std::to_string(p.i) + ", " + std::to_string(p.j) +
                                    ") lacks drone motion capture for perfect odometry");
      }
      pair.odometry_ij = geometry::RelativeMotion(*a.drone_truth, *b.drone_truth);
    } else {
      pair.odometry_ij = geometry::RelativeMotion(a.odometry, b.odometry);
    }
    if (subject_motion == SubjectMotionSource::kTruth) {
      if (!a.subject_truth || !b.subject_truth) {
        throw std::invalid_argument("pair (" + std::to_string(p.i) + ", " + std::to_string(p.j) +
                                    ") lacks subject motion capture for subject odometry");
      }
      pair.subject_motion_ij = geometry::RelativeMotion(*a.subject_truth, *b.subject_truth);
    }
    out.push_back(pair);
  }
  return out;
}

std::vector<geometry::TaskTarget> PropagatedStillTargets(const Flight& flight,
                                                         std::span<const int> frames,
                                                         const StillOptions& options) {
  const std::vector<FrameRun> runs = SubjectStillRuns(flight, options);
  std::vector<geometry::TaskTarget> targets;
  for (const int frame : frames) {
    const FrameRun* run = nullptr;
    for (const FrameRun& r : runs) {
      if (frame >= r.begin && frame < r.end) run = &r;
    }
    if (run == nullptr) {
      throw std::invalid_argument("frame " + std::to_string(frame) +
                                  " is not in a subject-still run; propagated targets need one");
    }
    const Sample& anchor = flight.samples[run->begin];
    if (!anchor.label) {
      throw std::invalid_argument("still run starting at frame " + std::to_string(run->begin) +
                                  " has no label to propagate");
    }
    const geometry::Pose4d odometry =
        geometry::RelativeMotion(anchor.odometry, flight.samples[frame].odometry);
    targets.push_back({frame, geometry::PropagateStillTarget(*anchor.label, odometry)});
  }
  return targets;
}

std::vector<NearestTarget> NearestTargetsWithin(const Flight& flight, std::span<const int> frames,
                                                std::span<const geometry::TaskTarget> targets, double horizon_s) {
  if (!std::isfinite(horizon_s) || horizon_s < 0) {
    throw std::invalid_argument("the horizon of carried errors must be a finite number of seconds >= 0, got " +
                                std::to_string(horizon_s));
  }
  if (!std::is_sorted(frames.begin(), frames.end())) {
    throw std::invalid_argument("carried errors need the frames in increasing order");
  }
  // target index by position in `frames`; -1 where the frame has none
  std::vector<int> target_at(frames.size(), -1);
  for (size_t t = 0; t < targets.size(); ++t) {
    const auto it = std::lower_bound(frames.begin(), frames.end(), targets[t].frame);
    if (it != frames.end() && *it == targets[t].frame) target_at[it - frames.begin()] = static_cast<int>(t);
  }
  const int64_t horizon_us = std::llround(horizon_s * 1e6);
  const int n = static_cast<int>(frames.size());
  const auto utime = [&](int k) { return flight.samples.at(frames[k]).utime; };
  std::vector<int> previous(n, -1), next(n, -1);  // the nearest target positions before and after
  for (int k = 1; k < n; ++k) previous[k] = target_at[k - 1] >= 0 ? k - 1 : previous[k - 1];
  for (int k = n - 2; k >= 0; --k) next[k] = target_at[k + 1] >= 0 ? k + 1 : next[k + 1];
  std::vector<NearestTarget> out;
  for (int k = 0; k < n; ++k) {
    if (target_at[k] >= 0) continue;
    int source = previous[k];
    if (next[k] >= 0 && (source < 0 || utime(next[k]) - utime(k) < utime(k) - utime(source))) source = next[k];
    if (source < 0 || std::llabs(utime(source) - utime(k)) > horizon_us) continue;
    out.push_back({k, source, target_at[source]});
  }
  return out;
}

std::vector<HeldRun> HeldRuns(const Flight& flight) {
  std::vector<HeldRun> runs;
  const auto by_utime = [](const Sample& sample, int64_t utime) { return sample.utime < utime; };
  for (const SubjectHold& hold : flight.holds) {
    const auto begin = std::lower_bound(flight.samples.begin(), flight.samples.end(), hold.utime_begin, by_utime);
    const auto end = std::upper_bound(flight.samples.begin(), flight.samples.end(), hold.utime_end,
                                      [](int64_t utime, const Sample& sample) { return utime < sample.utime; });
    if (begin == end) continue;
    geometry::Pose4d hover{0.0, 0.0, 0.0, 0.0};
    std::vector<double> yaws;
    for (auto sample = begin; sample != end; ++sample) {
      hover.x += sample->odometry.x;
      hover.y += sample->odometry.y;
      hover.z += sample->odometry.z;
      yaws.push_back(sample->odometry.phi);
    }
    const double n = static_cast<double>(end - begin);
    hover = {hover.x / n, hover.y / n, hover.z / n, CircularMean(yaws)};
    runs.push_back({{static_cast<int>(begin - flight.samples.begin()), static_cast<int>(end - flight.samples.begin())},
                    hold.pose, hover});
  }
  return runs;
}

std::vector<int> HeldFrames(const Flight& flight, std::span<const int> within) {
  const std::vector<HeldRun> runs = HeldRuns(flight);
  std::vector<int> out;
  for (const int frame : within) {
    if (std::any_of(runs.begin(), runs.end(), [&](const HeldRun& r) { return frame >= r.run.begin && frame < r.run.end; })) {
      out.push_back(frame);
    }
  }
  return out;
}

std::vector<geometry::TaskTarget> HoldTargets(const Flight& flight, std::span<const int> frames) {
  const std::vector<HeldRun> runs = HeldRuns(flight);
  std::vector<geometry::TaskTarget> targets;
  for (const int frame : frames) {
    const auto run = std::find_if(runs.begin(), runs.end(),
                                  [&](const HeldRun& r) { return frame >= r.run.begin && frame < r.run.end; });
    if (run == runs.end()) {
      throw std::invalid_argument("frame " + std::to_string(frame) + " is not in a hold; its target needs one");
    }
    const geometry::Pose4d odometry = geometry::RelativeMotion(run->hover, flight.samples[frame].odometry);
    targets.push_back({frame, geometry::PropagateStillTarget(run->pose, odometry)});
  }
  return targets;
}

}  // namespace nanotune::data
