#include "core/data/acquisition.h"

#include <algorithm>
#include <cmath>
#include <cstdio>
#include <stdexcept>

#include "core/data/augmentation.h"  // SeededRandom

namespace nanotune::data {
namespace {

std::string Num(double value) {
  char buffer[32];
  std::snprintf(buffer, sizeof buffer, "%.4g", value);
  return buffer;
}

std::string FlightName(const Flight& flight) {
  return flight.name.empty() ? std::string("(unnamed)") : "'" + flight.name + "'";
}

int64_t MedianInterval(std::span<const int> frames, const Flight& flight) {
  std::vector<int64_t> intervals;
  for (size_t k = 1; k < frames.size(); ++k) {
    intervals.push_back(flight.samples[frames[k]].utime - flight.samples[frames[k - 1]].utime);
  }
  if (intervals.empty()) return 0;
  std::nth_element(intervals.begin(), intervals.begin() + intervals.size() / 2, intervals.end());
  return intervals[intervals.size() / 2];
}

std::vector<int> AllFrames(const Flight& flight) {
  std::vector<int> all(flight.samples.size());
  for (size_t k = 0; k < all.size(); ++k) all[k] = static_cast<int>(k);
  return all;
}

// What the options imply for one flight, computed once and checked before any work.
struct SegmentPlan {
  int64_t duration_us = 0;
  int cap_frames = 0;              // most frames a segment may span
  std::vector<int> segment_end;    // per start frame: one past the segment's last frame
  std::vector<int> valid_starts;   // starts whose segment fits, obeys the cap, leaves a test set
};

void ValidateOptions(const Flight& flight, const AcquisitionOptions& o) {
  const int n = static_cast<int>(flight.samples.size());
  if (n < 2) {
    throw std::invalid_argument("flight " + FlightName(flight) + " has " + std::to_string(n) +
                                " frames; fine-tune set acquisition needs at least 2");
  }
  if (!(o.duration_s > 0.0)) {
    throw std::invalid_argument("fine-tune duration must be > 0 s, got " + Num(o.duration_s));
  }
  if (!(o.rate_hz > 0.0)) {
    throw std::invalid_argument("acquisition rate must be > 0 Hz, got " + Num(o.rate_hz));
  }
  if (o.size < 1) {
    throw std::invalid_argument("fine-tune set size must be >= 1, got " + std::to_string(o.size));
  }
  if (o.gap_frames < 0) {
    throw std::invalid_argument("gap must be >= 0 frames, got " + std::to_string(o.gap_frames));
  }
  if (o.folds < 1) {
    throw std::invalid_argument("folds must be >= 1, got " + std::to_string(o.folds));
  }
  if (!(o.max_finetune_fraction > 0.0 && o.max_finetune_fraction <= 1.0)) {
    throw std::invalid_argument("max fine-tune fraction must be in (0, 1], got " +
                                Num(o.max_finetune_fraction));
  }
  if (!std::isfinite(o.duration_s) || !std::isfinite(o.rate_hz)) {
    throw std::invalid_argument("fine-tune duration and rate must be finite, got " + Num(o.duration_s) + " s and " +
                                Num(o.rate_hz) + " Hz");
  }
  // In double: rate x duration can exceed any int (1e9 Hz x 128 s).
  const double max_size = std::floor(o.rate_hz * o.duration_s + 1e-9);
  if (o.size > max_size) {
    throw std::invalid_argument(
        "fine-tune set size " + std::to_string(o.size) + " exceeds rate x duration = " +
        Num(o.rate_hz) + " Hz x " + Num(o.duration_s) + " s = " + Num(max_size) +
        " frames; use a size <= " + Num(max_size) + ", a duration >= " +
        Num(o.size / o.rate_hz) + " s or a rate >= " + Num(o.size / o.duration_s) + " Hz");
  }
  const double flight_rate = FlightFrameRate(flight);
  if (o.rate_hz > flight_rate * 1.01) {
    throw std::invalid_argument("acquisition rate " + Num(o.rate_hz) +
                                " Hz is higher than the frame rate of flight " +
                                FlightName(flight) + " (" + Num(flight_rate) +
                                " Hz); use a rate <= " + Num(flight_rate) + " Hz");
  }
}

SegmentPlan PlanSegments(const Flight& flight, const AcquisitionOptions& o) {
  ValidateOptions(flight, o);
  const int n = static_cast<int>(flight.samples.size());
  SegmentPlan plan;
  plan.duration_us = std::llround(o.duration_s * 1e6);
  plan.cap_frames = static_cast<int>(std::floor(o.max_finetune_fraction * n + 1e-9));
  const int64_t period = MedianInterval(AllFrames(flight), flight);
  const int64_t last_utime = flight.samples.back().utime;
  plan.segment_end.resize(n);
  int end = 0;
  for (int s = 0; s < n; ++s) {
    const int64_t stop = flight.samples[s].utime + plan.duration_us;
    end = std::max(end, s);
    while (end < n && flight.samples[end].utime < stop) ++end;
    plan.segment_end[s] = end;
    // The window [t_s, t_s + duration) must be covered by the flight: its last frame,
    // due one period before `stop`, must exist (half a period of timing jitter allowed).
    const bool fits = stop - period - period / 2 <= last_utime;
    const int spanned = end - s;
    const int test_frames = std::max(0, s - o.gap_frames) + std::max(0, n - end - o.gap_frames);
    if (fits && spanned <= plan.cap_frames && test_frames >= 1) plan.valid_starts.push_back(s);
  }
  if (plan.valid_starts.empty()) {
    const double flight_rate = FlightFrameRate(flight);
    const int max_frames = std::min(plan.cap_frames, n - o.gap_frames - 1);
    std::string possible = max_frames >= 1 ? "the segment can span at most " +
                                                 std::to_string(max_frames) + " frames, i.e. " +
                                                 "a duration <= " + Num(max_frames / flight_rate) + " s"
                                           : "no segment is possible; use a smaller gap";
    throw std::invalid_argument(
        "a " + Num(o.duration_s) + " s fine-tune segment does not fit flight " +
        FlightName(flight) + " (" + std::to_string(n) + " frames at " + Num(flight_rate) +
        " Hz, " + Num(flight.duration_s()) + " s): with at most " +
        Num(100 * o.max_finetune_fraction) + "% of the frames (" +
        std::to_string(plan.cap_frames) + ") for fine-tuning and " +
        std::to_string(o.gap_frames) + " gap frames before a non-empty test part, " + possible);
  }
  if (static_cast<int>(plan.valid_starts.size()) < o.folds) {
    throw std::invalid_argument("flight " + FlightName(flight) + " allows only " +
                                std::to_string(plan.valid_starts.size()) +
                                " distinct starts for a " + Num(o.duration_s) +
                                " s segment, fewer than the " + std::to_string(o.folds) +
                                " folds requested; use at most " +
                                std::to_string(plan.valid_starts.size()) + " folds");
  }
  return plan;
}

FineTuneSplit BuildSplit(const Flight& flight, const AcquisitionOptions& o,
                         const SegmentPlan& plan, int segment_begin, int fold) {
  const int n = static_cast<int>(flight.samples.size());
  FineTuneSplit split;
  split.fold = fold;
  split.segment_begin = segment_begin;
  split.segment_end = plan.segment_end[segment_begin];
  const int64_t t0 = flight.samples[segment_begin].utime;
  int previous = segment_begin - 1;
  for (int k = 0; k < o.size; ++k) {
    const int64_t wanted = t0 + std::llround(k * 1e6 / o.rate_hz);
    // The frame nearest to the sampling time among those after the previous pick.
    auto it = std::lower_bound(flight.samples.begin() + previous + 1,
                               flight.samples.begin() + split.segment_end, wanted,
                               [](const Sample& s, int64_t t) { return s.utime < t; });
    int pick = static_cast<int>(it - flight.samples.begin());
    if (pick > previous + 1 &&
        (pick == split.segment_end ||
         wanted - flight.samples[pick - 1].utime <= flight.samples[pick].utime - wanted)) {
      --pick;
    }
    if (pick >= split.segment_end) {
      throw std::invalid_argument(
          "the segment at frame " + std::to_string(segment_begin) + " of flight " +
          FlightName(flight) + " has only " + std::to_string(split.finetune.size()) +
          " distinct frames for the " + std::to_string(o.size) + " sampling times at " +
          Num(o.rate_hz) + " Hz; use a smaller size or rate");
    }
    split.finetune.push_back(pick);
    previous = pick;
  }
  for (int k = 0; k < segment_begin - o.gap_frames; ++k) split.test.push_back(k);
  for (int k = split.segment_end + o.gap_frames; k < n; ++k) split.test.push_back(k);
  return split;
}

}  // namespace

double FlightFrameRate(const Flight& flight) {
  const int64_t interval = MedianInterval(AllFrames(flight), flight);
  if (interval <= 0) {
    throw std::invalid_argument("flight " + FlightName(flight) +
                                " has no frame interval (fewer than 2 frames)");
  }
  return 1e6 / static_cast<double>(interval);
}

std::vector<FineTuneSplit> AcquireFineTuneFolds(const Flight& flight,
                                                const AcquisitionOptions& options) {
  const SegmentPlan plan = PlanSegments(flight, options);
  // Distinct starts by a partial Fisher-Yates shuffle of the valid ones.
  std::vector<int> starts = plan.valid_starts;
  SeededRandom random(options.seed);
  std::vector<FineTuneSplit> folds;
  for (int f = 0; f < options.folds; ++f) {
    const int pick = f + random.UniformInt(static_cast<int>(starts.size()) - f);
    std::swap(starts[f], starts[pick]);
    folds.push_back(BuildSplit(flight, options, plan, starts[f], f));
  }
  return folds;
}

FineTuneSplit AcquireFineTuneSplit(const Flight& flight, const AcquisitionOptions& options,
                                   int segment_begin) {
  const SegmentPlan plan = PlanSegments(flight, options);
  if (!std::binary_search(plan.valid_starts.begin(), plan.valid_starts.end(), segment_begin)) {
    throw std::invalid_argument(
        "segment start frame " + std::to_string(segment_begin) + " is not valid for flight " +
        FlightName(flight) + "; valid starts are frames " +
        std::to_string(plan.valid_starts.front()) + ".." +
        std::to_string(plan.valid_starts.back()) + " (not all in between when both ends are used)");
  }
  return BuildSplit(flight, options, plan, segment_begin, 0);
}

std::vector<FrameIndexPair> PairsAtDelta(const Flight& flight, std::span<const int> firsts,
                                         std::span<const int> pool, double dt_s,
                                         double tolerance_s) {
  if (!(dt_s > 0.0)) {
    throw std::invalid_argument("state-consistency dt must be > 0 s, got " + Num(dt_s));
  }
  if (pool.size() < 2) {
    throw std::invalid_argument("state-consistency pairs need at least 2 frames, got " +
                                std::to_string(pool.size()));
  }
  const auto utime = [&](int frame) { return flight.samples.at(frame).utime; };
  const double span_s = (utime(pool.back()) - utime(pool.front())) * 1e-6;
  if (dt_s > span_s) {
    throw std::invalid_argument("state-consistency dt " + Num(dt_s) +
                                " s is longer than the fine-tune segment (" + Num(span_s) +
                                " s from first to last frame); use a dt <= " + Num(span_s) + " s");
  }
  const int64_t tolerance_us = tolerance_s >= 0.0 ? std::llround(tolerance_s * 1e6)
                                                  : MedianInterval(pool, flight) / 2;
  const int64_t dt_us = std::llround(dt_s * 1e6);
  std::vector<FrameIndexPair> pairs;
  for (const int i : firsts) {
    const int64_t wanted = utime(i) + dt_us;
    auto it = std::lower_bound(pool.begin(), pool.end(), wanted,
                               [&](int frame, int64_t t) { return utime(frame) < t; });
    int best = -1;
    int64_t best_error = 0;
    for (auto c = (it == pool.begin() ? it : it - 1); c != pool.end() && c <= it; ++c) {
      if (*c <= i) continue;
      const int64_t error = std::llabs(utime(*c) - wanted);
      if (best < 0 || error < best_error) {
        best = *c;
        best_error = error;
      }
    }
    if (best >= 0 && best_error <= tolerance_us) pairs.push_back({i, best});
  }
  if (pairs.empty()) {
    throw std::invalid_argument("no frame pairs " + Num(dt_s) + " s apart (within " +
                                Num(tolerance_us * 1e-6) + " s) among " +
                                std::to_string(firsts.size()) + " first frames and " +
                                std::to_string(pool.size()) + " candidates");
  }
  return pairs;
}

namespace {

// |difference| / dt between the neighbours of every frame (central, one-sided at the
// ends) of a quantity of the subject's motion capture.
template <typename Difference>
std::vector<double> SubjectRates(const Flight& flight, const Difference& difference) {
  const int n = static_cast<int>(flight.samples.size());
  for (int k = 0; k < n; ++k) {
    if (!flight.samples[k].subject_truth) {
      throw std::invalid_argument("flight " + FlightName(flight) + " frame " + std::to_string(k) +
                                  " has no subject_truth; subject speeds need it on every frame");
    }
  }
  std::vector<double> rates(n, 0.0);
  if (n < 2) return rates;
  for (int k = 0; k < n; ++k) {
    const int a = std::max(0, k - 1), b = std::min(n - 1, k + 1);
    const double dt = (flight.samples[b].utime - flight.samples[a].utime) * 1e-6;
    rates[k] = difference(*flight.samples[a].subject_truth, *flight.samples[b].subject_truth) / dt;
  }
  return rates;
}

}  // namespace

std::vector<double> SubjectSpeeds(const Flight& flight) {
  return SubjectRates(flight, [](const geometry::Pose4d& p, const geometry::Pose4d& q) {
    return std::sqrt((q.x - p.x) * (q.x - p.x) + (q.y - p.y) * (q.y - p.y) + (q.z - p.z) * (q.z - p.z));
  });
}

std::vector<double> SubjectTurnRates(const Flight& flight) {
  return SubjectRates(flight, [](const geometry::Pose4d& p, const geometry::Pose4d& q) {
    return std::abs(geometry::WrapAngle(q.phi - p.phi));
  });
}

std::vector<FrameRun> SubjectStillRuns(const Flight& flight, const StillOptions& options) {
  const std::vector<double> speeds = SubjectSpeeds(flight);
  const std::vector<double> turn_rates = SubjectTurnRates(flight);
  const int n = static_cast<int>(speeds.size());
  const auto still = [&](int k) {
    return speeds[k] <= options.max_speed_mps &&
           (options.max_turn_rate_radps < 0 || turn_rates[k] <= options.max_turn_rate_radps);
  };
  const int64_t min_duration_us = std::llround(options.min_duration_s * 1e6);
  std::vector<FrameRun> runs;
  for (int k = 0; k < n;) {
    if (!still(k)) {
      ++k;
      continue;
    }
    int end = k;
    while (end < n && still(end)) ++end;
    if (flight.samples[end - 1].utime - flight.samples[k].utime >= min_duration_us) {
      runs.push_back({k, end});
    }
    k = end;
  }
  return runs;
}

std::vector<int> SubjectStillFrames(const Flight& flight, std::span<const int> within,
                                    const StillOptions& options) {
  std::vector<bool> still(flight.samples.size(), false);
  for (const FrameRun& run : SubjectStillRuns(flight, options)) {
    std::fill(still.begin() + run.begin, still.begin() + run.end, true);
  }
  std::vector<int> out;
  for (const int frame : within) {
    if (still.at(frame)) out.push_back(frame);
  }
  return out;
}

std::optional<std::vector<FrameRun>> KnownStillRuns(const Flight& flight, const StillOptions& options) {
  const bool have_subject = !flight.samples.empty() &&
                            std::all_of(flight.samples.begin(), flight.samples.end(),
                                        [](const Sample& s) { return s.subject_truth.has_value(); });
  if (!have_subject) return std::nullopt;
  return SubjectStillRuns(flight, options);
}

std::vector<FrameIndexPair> PairsWithinRuns(const Flight& flight, std::span<const int> firsts,
                                            std::span<const int> pool, std::span<const FrameRun> runs,
                                            double dt_s) {
  if (!(dt_s > 0.0)) {
    throw std::invalid_argument("state-consistency dt must be > 0 s, got " + Num(dt_s));
  }
  const auto inside = [](std::span<const int> frames, const FrameRun& run) {
    std::vector<int> out;
    for (const int frame : frames) {
      if (frame >= run.begin && frame < run.end) out.push_back(frame);
    }
    return out;
  };
  const int64_t dt_us = std::llround(dt_s * 1e6);
  std::vector<FrameIndexPair> pairs;
  for (const FrameRun& run : runs) {
    if (flight.samples.at(run.end - 1).utime - flight.samples.at(run.begin).utime < dt_us / 2) continue;
    const std::vector<int> run_firsts = inside(firsts, run), run_pool = inside(pool, run);
    if (run_firsts.empty() || run_pool.size() < 2) continue;
    try {
      for (const FrameIndexPair& p : PairsAtDelta(flight, run_firsts, run_pool, dt_s)) pairs.push_back(p);
    } catch (const std::invalid_argument&) {
      // this run is shorter than dt, or has no frame at the right time
    }
  }
  std::sort(pairs.begin(), pairs.end(), [](const FrameIndexPair& a, const FrameIndexPair& b) { return a.i < b.i; });
  return pairs;
}

std::vector<int> RandomSubset(std::span<const int> frames, int count, uint64_t seed,
                              const std::string& what) {
  if (count < 0 || count > static_cast<int>(frames.size())) {
    throw std::invalid_argument("requested " + std::to_string(count) + " " + what + " but only " +
                                std::to_string(frames.size()) + " are available");
  }
  std::vector<int> pool(frames.begin(), frames.end());
  SeededRandom random(seed);
  for (int k = 0; k < count; ++k) {
    std::swap(pool[k], pool[k + random.UniformInt(static_cast<int>(pool.size()) - k)]);
  }
  pool.resize(count);
  std::sort(pool.begin(), pool.end());
  return pool;
}

}  // namespace nanotune::data
