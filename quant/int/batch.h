#pragma once
// Batches of the integer (GAP8) fine-tune, in integer arithmetic: the float path's
// train::MakeFineTuneBatch (items, per-item seeds, augmentation order) with the
// integer augmentation of quant/int/augment.h, and the epoch order and batch seeds of
// core/train/trainer.h. The host selects the items (train::BuildFineTuneItems: which
// frames, which pairs) and hands them over in Q16 (FixedFromDoubleBits, ieee.h).

#include <cstdint>
#include <span>
#include <vector>

#include "quant/int/augment.h"
#include "quant/int/losses.h"

namespace nanotune::quant {

// The fine-tune items with flight frame indices: TaskTargetQ::row and PairQ::i/j are
// indices into the flight's frames here (rows of the batch in BatchQ).
struct FineTuneItemsQ {
  std::vector<TaskTargetQ> task;
  std::vector<PairQ> pairs;
  int64_t size() const { return static_cast<int64_t>(task.size() + pairs.size()); }
};

// The flight's frames as the batch reads them: `rows` x `cols` bytes each, contiguous.
struct FrameSet {
  std::vector<const uint8_t*> frames;
  int rows = 0, cols = 0;
  int64_t pixels() const { return int64_t{rows} * cols; }
};

// One batch: the frames in batch order (n x rows x cols bytes) and the loss terms on
// their rows, as train::FineTuneBatch.
struct BatchQ {
  std::vector<uint8_t> images;
  int frames = 0;
  std::vector<TaskTargetQ> task;
  std::vector<PairQ> pairs;
};

// Builds the batch of items `batch` (item k < items.task.size() is task target k, the
// rest pairs) with item seeds MixSeed(seed, item) as the float path's
// SeededRandom::DeriveSeed; augmented as data::Augment does when `augment` (a task
// frame: flip draw, photometric draws, flip; a pair: flip and reversal draws,
// photometric draws of each frame, flip, reversal). Items run in parallel on `threads`;
// each item's bytes depend on its seed alone, so the batch does not depend on the
// thread count. Throws std::invalid_argument naming a frame index outside `frames`.
void MakeBatchQ(const FrameSet& frames, const FineTuneItemsQ& items, std::span<const int64_t> batch, uint64_t seed,
                bool augment, const AugmentationOptionsQ& options, int threads, BatchQ* out);


// The Q30 loss weights of the float objective (core/train/finetune.cc): task
// items / (batch_items 4 task_items), state consistency lambda times the same with
// pairs; 0 where the batch has no such term. lambda is Q16.
struct LossWeightsQ30 {
  int64_t task = 0, state_consistency = 0;
};
LossWeightsQ30 BatchLossWeights(const FineTuneItemsQ& items, const BatchQ& batch, int64_t batch_items,
                                int64_t lambda_sc_q16);

}  // namespace nanotune::quant
