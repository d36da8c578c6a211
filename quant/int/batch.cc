#include "quant/int/batch.h"

#include <random>
#include <stdexcept>
#include <string>
#include <utility>

#include "core/util/mix64.h"
#include "quant/int/fixed_point.h"

namespace nanotune::quant {
namespace {

// The noise stream of frame `k` (0, or 1 for a pair's second) of the item with `seed`:
// apart from the item's draw stream, which keeps the float path's word order.
constexpr uint64_t kNoiseStream = 0x6e6f697365ull;  // "noise"
uint64_t NoiseSeed(uint64_t item_seed, uint64_t k) { return MixSeed(MixSeed(item_seed, kNoiseStream), k); }

const uint8_t* Frame(const FrameSet& frames, int index) {
  if (index < 0 || index >= static_cast<int>(frames.frames.size())) {
    throw std::invalid_argument("batch: frame index " + std::to_string(index) + " outside the " +
                                std::to_string(frames.frames.size()) + " frames of the flight");
  }
  if (frames.frames[index] == nullptr) throw std::invalid_argument("batch: frame " + std::to_string(index) + " was not given");
  return frames.frames[index];
}

void CopyOrAugment(const FrameSet& frames, int index, bool photometric, const PhotometricOptionsQ& options,
                   ItemRandom& random, uint64_t noise_seed, uint8_t* out) {
  const std::span<const uint8_t> in(Frame(frames, index), frames.pixels());
  if (photometric) {
    AugmentPhotometricQ(in, frames.rows, frames.cols, options, random, noise_seed, {out, in.size()});
  } else {
    std::copy(in.begin(), in.end(), out);
  }
}

// data::Augment(TrainingFrame): flip draw, photometric, flip.
void TaskItem(const FrameSet& frames, const TaskTargetQ& item, uint64_t seed, bool augment,
              const AugmentationOptionsQ& options, uint8_t* out, PoseQ16* target) {
  ItemRandom random(seed);
  const bool flip = augment && random.Bernoulli(options.flip_threshold53);
  CopyOrAugment(frames, item.row, augment && options.photometric, options.photometric_options, random,
                NoiseSeed(seed, 0), out);
  *target = item.target;
  if (flip) {
    FlipFrameHorizontally({out, static_cast<size_t>(frames.pixels())}, frames.rows, frames.cols);
    *target = MirrorPoseQ16(*target);
  }
}

// data::Augment(TrainingPair): flip and reversal draws, photometric of each frame,
// flip, reversal (the frames swap and both motions invert).
void PairItem(const FrameSet& frames, const PairQ& item, uint64_t seed, bool augment,
              const AugmentationOptionsQ& options, uint8_t* out, PairQ* pair) {
  ItemRandom random(seed);
  const bool flip = augment && random.Bernoulli(options.flip_threshold53);
  const bool reverse = augment && random.Bernoulli(options.reverse_threshold53);
  const int64_t pixels = frames.pixels();
  uint8_t* first = out;
  uint8_t* second = out + pixels;
  const bool photometric = augment && options.photometric;
  CopyOrAugment(frames, item.i, photometric, options.photometric_options, random, NoiseSeed(seed, 0), first);
  CopyOrAugment(frames, item.j, photometric, options.photometric_options, random, NoiseSeed(seed, 1), second);
  pair->odometry_ij = item.odometry_ij;
  pair->subject_motion_ij = item.subject_motion_ij;
  if (flip) {
    FlipFrameHorizontally({first, static_cast<size_t>(pixels)}, frames.rows, frames.cols);
    FlipFrameHorizontally({second, static_cast<size_t>(pixels)}, frames.rows, frames.cols);
    pair->odometry_ij = MirrorPoseQ16(pair->odometry_ij);
    pair->subject_motion_ij = MirrorPoseQ16(pair->subject_motion_ij);
  }
  if (reverse) {
    std::swap_ranges(first, first + pixels, second);
    pair->odometry_ij = InversePoseQ16(pair->odometry_ij);
    pair->subject_motion_ij = InversePoseQ16(pair->subject_motion_ij);
  }
}

}  // namespace

void MakeBatchQ(const FrameSet& frames, const FineTuneItemsQ& items, std::span<const int64_t> batch, uint64_t seed,
                bool augment, const AugmentationOptionsQ& options, int threads, BatchQ* out) {
  if (augment) CheckAugmentationOptions(options);
  const int64_t task_items = static_cast<int64_t>(items.task.size());
  // Each item's first row: task items take one frame, pairs two.
  std::vector<int> first_row(batch.size() + 1, 0);
  for (size_t k = 0; k < batch.size(); ++k) {
    if (batch[k] < 0 || batch[k] >= items.size()) {
      throw std::invalid_argument("batch: item " + std::to_string(batch[k]) + " outside the " +
                                  std::to_string(items.size()) + " items");
    }
    first_row[k + 1] = first_row[k] + (batch[k] < task_items ? 1 : 2);
  }
  out->frames = first_row.back();
  out->images.resize(static_cast<size_t>(out->frames * frames.pixels()));
  std::vector<PoseQ16> targets(batch.size());
  std::vector<PairQ> pairs(batch.size());
  std::string error;
#pragma omp parallel for num_threads(std::max(1, threads)) schedule(dynamic)
  for (int64_t k = 0; k < static_cast<int64_t>(batch.size()); ++k) {
    const int64_t item = batch[k];
    const uint64_t item_seed = MixSeed(seed, static_cast<uint64_t>(item));
    uint8_t* image = out->images.data() + first_row[k] * frames.pixels();
    try {
      if (item < task_items) TaskItem(frames, items.task[item], item_seed, augment, options, image, &targets[k]);
      else PairItem(frames, items.pairs[item - task_items], item_seed, augment, options, image, &pairs[k]);
    } catch (const std::invalid_argument& e) {
#pragma omp critical
      error = e.what();
    }
  }
  if (!error.empty()) throw std::invalid_argument(error);
  out->task.clear();
  out->pairs.clear();
  for (size_t k = 0; k < batch.size(); ++k) {
    if (batch[k] < task_items) {
      out->task.push_back({first_row[k], targets[k]});
    } else {
      out->pairs.push_back({first_row[k], first_row[k] + 1, pairs[k].odometry_ij, pairs[k].subject_motion_ij});
    }
  }
}

LossWeightsQ30 BatchLossWeights(const FineTuneItemsQ& items, const BatchQ& batch, int64_t batch_items,
                                int64_t lambda_sc_q16) {
  LossWeightsQ30 w;
  const int64_t n_items = items.size();
  if (!batch.task.empty()) {
    w.task = static_cast<int64_t>(
        DivRound(int128{n_items} << 30, int128{batch_items} * 4 * static_cast<int64_t>(items.task.size())));
  }
  if (!batch.pairs.empty()) {
    w.state_consistency = static_cast<int64_t>(DivRound((int128{n_items} * lambda_sc_q16) << 14,
                                                        int128{batch_items} * 4 * static_cast<int64_t>(items.pairs.size())));
  }
  return w;
}

}  // namespace nanotune::quant
