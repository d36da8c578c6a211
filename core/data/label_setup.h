#pragma once
// The label setups of the paper's Fig. "losses": which loss terms a fine-tuning run
// uses, on which frames, and where their targets come from.
//
//   name                 paper                      task loss             state consistency
//   ideal                t(a)                       all frames, truth     -
//   sc-perfect           sc(a, dD, dH)              -                     all, drone truth, subject truth
//   sc-noisy             sc(a, dD~, dH)             -                     all, onboard odometry, subject truth
//   sc-unknown           sc(a, dD~, H unknown)      -                     all, onboard odometry, still
//   sc-unknown-perfect   sc(a, dD, H unknown)       -                     all, drone truth, still
//   t32+sc               t(s32) + sc(a, dD~, -)     32 still frames       all, onboard odometry, still
//   t32+sc128            t(s32) + sc(s128, dD~, -)  32 still frames       128 still first frames, odometry, still
//
// "truth" = motion capture (drone_truth / subject_truth); "still" = subject motion
// assumed to be the identity. Subject-still frames: speed <= 0.1 m/s for >= 1 s.
// The t(s32) targets are known at the first frame of each still run and carried to
// the run's other frames by the onboard odometry (eq. 2): PropagatedStillTargets.

#include <span>
#include <string>
#include <string_view>
#include <vector>

#include "core/data/acquisition.h"
#include "core/data/flight.h"
#include "core/geometry/state_consistency.h"

namespace nanotune::data {

enum class LabelSetup {
  kIdeal,
  kScPerfect,
  kScNoisy,
  kScUnknown,
  kScUnknownPerfect,
  kT32Sc,
  kT32Sc128,
};

// Where the drone's motion D_i -> D_j of a pair comes from.
enum class DroneMotionSource { kTruth, kOdometry };
// Where the subject's motion H_i -> H_j of a pair comes from.
enum class SubjectMotionSource { kTruth, kAssumedStill };

struct LabelSetupSpec {
  LabelSetup setup;
  const char* name;         // command-line name
  const char* paper_name;   // the paper's notation
  const char* description;  // one line for --help and reports
  bool task_all;            // task loss on every fine-tune frame, ground-truth labels
  int task_still_count;     // task loss on this many random still frames (0: none)
  bool state_consistency;   // uses the state-consistency loss
  int sc_still_count;       // 0: pairs start at every fine-tune frame; N: at N random still frames
  DroneMotionSource drone_motion;
  SubjectMotionSource subject_motion;

  // The flight channels a setup needs (checked by CheckFlightSupports).
  bool NeedsLabels() const { return task_all || task_still_count > 0; }
  bool NeedsDroneTruth() const {
    return state_consistency && drone_motion == DroneMotionSource::kTruth;
  }
  // Subject truth gives subject motion, and still frames (mocap stands in for a detector).
  bool NeedsSubjectTruth() const {
    return (state_consistency && subject_motion == SubjectMotionSource::kTruth) ||
           task_still_count > 0 || sc_still_count > 0;
  }
};

std::span<const LabelSetupSpec> AllLabelSetups();
const LabelSetupSpec& Spec(LabelSetup setup);
std::string ToString(LabelSetup setup);
// "ideal, sc-perfect, ..." for messages.
std::string ValidLabelSetupNames();
// Throws std::invalid_argument naming the bad value and listing the valid names.
LabelSetup ParseLabelSetup(std::string_view name);

// Throws std::invalid_argument when a frame of `frames` lacks a channel the setup needs
// (labels, drone or subject truth), naming the setup, the frame and the channel. The
// t32 setups need no subject truth when the operator's holds cover some of `frames`:
// their labels and still frames then come from the holds.
void CheckFlightSupports(const Flight& flight, std::span<const int> frames, LabelSetup setup);

// Eq. 3 pairs over flight frames (PosePair::i/j are flight indices; remap them to
// batch rows before calling the losses), motions taken from the given sources.
std::vector<geometry::PosePair> PosePairsFromFlight(const Flight& flight,
                                                    std::span<const FrameIndexPair> pairs,
                                                    DroneMotionSource drone_motion,
                                                    SubjectMotionSource subject_motion);

// Eq. 2 targets for still frames (TaskTarget::frame is the flight index): each frame's
// target is the label at the first frame of its still run, carried by the onboard
// odometry. Throws when a frame is not in a still run or the run's first label is absent.
std::vector<geometry::TaskTarget> PropagatedStillTargets(const Flight& flight,
                                                         std::span<const int> frames,
                                                         const StillOptions& options = {});

// ---- Errors carried to the frames next to a target --------------------------------------

// A frame of `frames` without a task target whose nearest target frame (in time) is at
// most the horizon away: `frame` and `source` index `frames` (the frame, the target's
// frame), `target` indexes the targets. Over a couple of seconds the view changes
// little, and so does the error a network trained elsewhere makes on it, so the start
// model's error at `source` is a label for `frame` (train::CarriedErrorTargets).
struct NearestTarget {
  int frame = 0;
  int source = 0;
  int target = 0;
  bool operator==(const NearestTarget&) const = default;
};
// One per such frame, in the order of `frames` (increasing flight indices); the
// earlier target frame on a tie; targets whose frame is not in `frames` are not used.
// Throws std::invalid_argument when horizon_s is negative or not finite.
std::vector<NearestTarget> NearestTargetsWithin(const Flight& flight, std::span<const int> frames,
                                                std::span<const geometry::TaskTarget> targets, double horizon_s);

// ---- The operator's holds (the paper's cooperative scenario) ---------------------------

// A hold's frames: those whose utime lies in [utime_begin, utime_end], the stated pose,
// and the hover point it is stated from (the frames' mean odometry pose, yaw the
// circular mean).
struct HeldRun {
  FrameRun run;
  geometry::Pose4d pose;
  geometry::Pose4d hover;
};
// One per hold that covers at least one frame, in order.
std::vector<HeldRun> HeldRuns(const Flight& flight);
// The frames of `within` (increasing flight indices) that a hold covers.
std::vector<int> HeldFrames(const Flight& flight, std::span<const int> within);
// Eq. 2 targets of held frames: the stated pose carried from the hover point to each
// frame by the onboard odometry (the subject holds still while the drone wobbles).
// Throws when a frame is not held.
std::vector<geometry::TaskTarget> HoldTargets(const Flight& flight, std::span<const int> frames);

}  // namespace nanotune::data
