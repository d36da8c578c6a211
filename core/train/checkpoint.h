#pragma once
// A training run's checkpoint: everything a resumed run needs to take the steps the
// uninterrupted run would have taken, bit for bit. The randomness of training is
// counter-based (the data order from (seed, epoch), augmentation and dropout from
// (seed, step)), so the "RNG state" is the seed with the step count; the data order
// of the next epoch is stored as well and checked on resume (a different training
// flight or seed is refused rather than silently continued).
//
// File format (one file, written atomically): the line "nanotune-checkpoint 1\n",
// an 8-byte little-endian length, a JSON header of that length (the run's settings,
// progress, the caller's bookkeeping and a manifest of the tensors), then the tensors'
// floats and the data order's int64s, in the manifest's order.

#include <cstdint>
#include <map>
#include <string>
#include <string_view>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/nn/model.h"
#include "core/train/optimizer.h"

namespace nanotune::train {

struct TrainingCheckpoint {
  nlohmann::json run;              // settings that must match to resume (batch, lr, seed, shards, ...)
  int epochs_done = 0;
  uint64_t steps_done = 0;
  std::vector<int64_t> next_order;  // the item order of epoch epochs_done + 1
  nlohmann::json bookkeeping;       // the caller's (pretraining: best epoch, history)
  nn::Model model;                  // weights and running statistics after epochs_done
  std::map<std::string, Adam::Moments> adam;
};

std::string EncodeCheckpoint(const TrainingCheckpoint& checkpoint);

// Reads what EncodeCheckpoint wrote; `like` gives the model's spec and shapes (the
// network the run trains). Throws std::runtime_error naming `path` when the bytes are
// not a checkpoint, are truncated, or hold tensors of other shapes than `like`.
TrainingCheckpoint DecodeCheckpoint(std::string_view bytes, const nn::Model& like, const std::string& path);

// Atomic write (core/util/atomic_file.h), and the whole file's bytes.
void WriteCheckpoint(const std::string& path, const TrainingCheckpoint& checkpoint);
std::string ReadCheckpointBytes(const std::string& path);

// Throws std::invalid_argument naming the first setting of `run` that differs from the
// checkpoint's (so `--resume` with another --batch is refused, not continued).
void CheckSameRun(const nlohmann::json& checkpoint_run, const nlohmann::json& run, const std::string& path);

}  // namespace nanotune::train
