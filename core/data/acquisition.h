#pragma once
// Fine-tune set acquisition, the paper's protocol (Sec. "Experiment setup"): from one
// flight, a temporally contiguous segment of `duration_s` is the fine-tuning flight;
// frames are taken in order from it at `rate_hz` until `size` frames are collected;
// `gap_frames` flight frames on each side of the segment are discarded so that test
// frames are not correlated with fine-tune frames; the rest of the flight is the test
// set. Several folds use different random segment starts. The segment may span at
// most `max_finetune_fraction` of the flight's frames.
//
// The whole segment (not just the sampled frames) is withheld from the test set, so a
// fold's test set does not depend on `size` or `rate_hz`: runs that differ only in
// those are evaluated on the same frames.
//
// All functions validate their request first and throw std::invalid_argument, with a
// message saying what would be possible, before doing any work.

#include <cstdint>
#include <optional>
#include <span>
#include <string>
#include <vector>

#include "core/data/flight.h"

namespace nanotune::data {

struct AcquisitionOptions {
  double duration_s = 128.0;  // flight time of the fine-tune segment
  double rate_hz = 4.0;       // acquisition rate inside the segment (<= the flight's rate)
  int size = 512;             // frames to collect; at most floor(rate_hz * duration_s)
  // Flight frames discarded on each side between the segment and the test part
  // (the paper: 100 samples = 25 s at 4 Hz). Counted in the flight's own frames.
  int gap_frames = 100;
  int folds = 3;                        // distinct random segment starts
  double max_finetune_fraction = 0.75;  // of the flight's frames the segment may span
  uint64_t seed = 0;                    // draws the segment starts
};

struct FineTuneSplit {
  int fold = 0;
  int segment_begin = 0;      // flight indices [segment_begin, segment_end) of the segment
  int segment_end = 0;
  std::vector<int> finetune;  // the sampled frames, increasing flight indices
  std::vector<int> test;      // frames outside the segment and its gaps, increasing
};

// The folds of `options.folds` distinct random segments, drawn from `options.seed`.
std::vector<FineTuneSplit> AcquireFineTuneFolds(const Flight& flight,
                                                const AcquisitionOptions& options);

// One split with the segment starting at flight frame `segment_begin` (for a
// reproducible, hand-chosen segment). Throws when that start is not valid.
FineTuneSplit AcquireFineTuneSplit(const Flight& flight, const AcquisitionOptions& options,
                                   int segment_begin);

// The flight's frame rate from the median frame interval, Hz.
double FlightFrameRate(const Flight& flight);

// ---- State-consistency pairs -------------------------------------------------------

struct FrameIndexPair {
  int i = 0;  // earlier frame (flight index)
  int j = 0;  // later frame, about dt after i
  bool operator==(const FrameIndexPair&) const = default;
};

// Pairs (i, j) with i from `firsts` and j the frame of `pool` nearest to t_i + dt_s,
// kept when it is within `tolerance_s` of that time (default, tolerance_s < 0: half
// the pool's median frame interval). Both lists hold increasing flight indices; pass
// the fine-tune set as both for sc(a), or a still subset as `firsts` for sc(s128).
// Throws when dt_s <= 0, when dt_s is longer than the pool's time span, or when no pair
// is found.
std::vector<FrameIndexPair> PairsAtDelta(const Flight& flight, std::span<const int> firsts,
                                         std::span<const int> pool, double dt_s,
                                         double tolerance_s = -1.0);

// ---- Subject-still frames -------------------------------------------------------------

// The paper's subject-still criterion, speed <= 0.1 m/s for >= 1 s, and a heading
// rate bound of its own: a subject who turns on the spot barely moves, yet its phi
// changes, and a pair that assumes it still drags phi. The bound is the speed's in the
// loss's units (1 m weighs as 1 rad): 0.1 rad/s. A negative bound ignores the heading
// (the paper's criterion alone).
struct StillOptions {
  double max_speed_mps = 0.1;
  double max_turn_rate_radps = 0.1;
  double min_duration_s = 1.0;
};

struct FrameRun {
  int begin = 0;  // flight indices [begin, end)
  int end = 0;
  bool operator==(const FrameRun&) const = default;
};

// The subject's horizontal+vertical speed at every frame from subject_truth by
// central finite differences (one-sided at the ends). In the field this would come
// from a detector; here motion capture stands in for it. Throws when a frame lacks
// subject_truth.
std::vector<double> SubjectSpeeds(const Flight& flight);
// The rate of the subject's heading |d phi / dt| at every frame, likewise (rad/s).
std::vector<double> SubjectTurnRates(const Flight& flight);

// Maximal runs of frames whose speed is <= max_speed_mps and turn rate <=
// max_turn_rate_radps, lasting >= min_duration_s
// (last frame time - first frame time).
std::vector<FrameRun> SubjectStillRuns(const Flight& flight, const StillOptions& options = {});

// The frames of `within` (increasing flight indices) that lie in a still run.
std::vector<int> SubjectStillFrames(const Flight& flight, std::span<const int> within,
                                    const StillOptions& options = {});

// The runs in which the flight knows the subject to be still: from the subject's
// motion capture (SubjectStillRuns) when every frame has it; nullopt when the flight
// knows nothing of the subject's motion.
std::optional<std::vector<FrameRun>> KnownStillRuns(const Flight& flight, const StillOptions& options = {});

// The pairs of PairsAtDelta(flight, firsts, pool, dt_s) whose two frames lie in the
// same run (both in [begin, end)), so that the subject is still over the whole pair and
// not only at its first frame. Empty (no throw) when there is none; throws like
// PairsAtDelta for dt_s <= 0.
std::vector<FrameIndexPair> PairsWithinRuns(const Flight& flight, std::span<const int> firsts,
                                            std::span<const int> pool, std::span<const FrameRun> runs,
                                            double dt_s);

// `count` frames drawn without replacement from `frames` with `seed`, returned in
// increasing order. Throws when there are fewer than `count`, naming `what`
// (e.g. "subject-still frames in the fine-tune set").
std::vector<int> RandomSubset(std::span<const int> frames, int count, uint64_t seed,
                              const std::string& what);

}  // namespace nanotune::data
