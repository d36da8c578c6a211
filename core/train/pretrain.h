#pragma once
// Supervised pretraining of Frontnet on a (simulated) training flight with the
// paper's best-validation selection: after every epoch the model is evaluated on a
// validation flight and the best one so far is saved, with a JSON record of the run
// (per-epoch loss, learning rate, validation MAE and R^2 per output).
//
// Files: while training, the best checkpoint is OUT.partial and the record
// OUT.partial.json ("complete": false), so an interrupted run never leaves an OUT
// that looks finished (and a model already at OUT stays untouched). When the last
// epoch is done, OUT.partial becomes OUT and the record OUT.json ("complete": true).
// Every file goes through core/util/atomic_file.h or an atomic rename.
//
// After every epoch the run also writes OUT.ckpt (core/train/checkpoint.h: weights,
// Adam moments, epoch and step, the next epoch's data order, the best-epoch
// bookkeeping); `resume` continues from it to the bits of an uninterrupted run, and a
// completed run removes it.
//
// Data parallel (`shards`, `world`: core/train/shard_sum.h, docs/scaling.md): every
// rank trains its shards of each batch; validation, the best-epoch choice and every
// file are rank 0's alone.

#include <array>
#include <cstdint>
#include <span>
#include <string>
#include <vector>

#include <nlohmann/json.hpp>

#include "core/data/augmentation.h"
#include "core/data/flight.h"
#include "core/nn/network.h"
#include "core/util/mpi_world.h"

namespace nanotune::train {

// Augmentation for pretraining: the fine-tuning defaults, with an exposure gain
// (0.6 to 1.6) that darkens as often as it brightens, since the deployment camera's
// frames may be darker than the pretraining world's.
data::AugmentationOptions PretrainAugmentation();

enum class LrSchedule {
  kConstant,
  kCosine,  // from lr at epoch 1 down to lr * min_lr_fraction at the last epoch
};

struct PretrainOptions {
  int epochs = 30;
  int batch_size = 32;
  double lr = 1e-3;  // Adam (PyTorch defaults otherwise)
  LrSchedule schedule = LrSchedule::kCosine;
  double min_lr_fraction = 0.05;
  uint64_t seed = 0;  // initialisation is the caller's; shuffling, augmentation, dropout
  int threads = 2;    // network and batch preparation
  bool augment = true;
  data::AugmentationOptions augmentation = PretrainAugmentation();
  bool progress = true;
  int shards = 1;                    // of each batch (batch norm per shard; 1: the plain step)
  const MpiWorld* world = nullptr;   // spreads the shards over its ranks
  int stop_after_epochs = 0;         // > 0: stop there, as a killed run would (tests)
};

// Where the run writes: the ONNX model (record beside it, OUT.json).
struct PretrainOutput {
  std::string model_path;
  bool overwrite = false;       // replace an existing OUT / OUT.json
  nlohmann::json record_extra;  // merged into the record (command line, data paths, ...)
  bool resume = false;          // continue from OUT.ckpt
};

// OUT.ckpt: the checkpoint beside the model.
std::string CheckpointPath(const std::string& model_path);

struct PretrainEpoch {
  int epoch = 0;
  double loss = 0.0;
  double lr = 0.0;
  double seconds = 0.0;  // training part of the epoch
  double val_mae = 0.0;
  double val_r2 = 0.0;
  std::array<double, 4> val_mae_per_output{};
  std::array<double, 4> val_r2_per_output{};
};

struct PretrainResult {
  int best_epoch = 0;
  double best_val_mae = 0.0;
  std::vector<PretrainEpoch> history;
  double seconds = 0.0;            // wall time, validation included
  double train_frames_per_second = 0.0;  // training passes only (batch preparation included)
  double exchange_seconds_per_step = 0.0;  // summing the shards' gradients (0 unsharded)
  double wait_seconds_per_step = 0.0;      // MPI: waiting for the slowest rank first
  bool complete = false;                 // false: stopped by stop_after_epochs (OUT.ckpt kept)
};

// The learning rate of `epoch` (1-based) of `options.epochs`.
double PretrainLearningRate(const PretrainOptions& options, int epoch);

// Throws before any work: std::invalid_argument when OUT or OUT.json exists and
// overwrite is off, when OUT.ckpt exists and neither resume nor overwrite is on, or
// when resume is on and OUT.ckpt does not exist; std::runtime_error naming the folder
// when it does not exist or is not writable.
void CheckPretrainOutput(const PretrainOutput& output);

// Throws std::invalid_argument naming `what`, the layer and the tensor when a
// parameter or buffer is NaN or infinite (e.g. an --init model that diverged).
void CheckFiniteModel(const nn::Model& model, const std::string& what);

// Configures `network` for pretraining (all layers, batch-statistics batch norm,
// dropout), trains it on `train_frames` (labelled) and keeps the epoch with the
// lowest validation MAE; `network` ends with the best model. Progress on stderr.
PretrainResult Pretrain(nn::Network& network, const data::Flight& train, std::span<const int> train_frames,
                        const data::Flight& val, std::span<const int> val_frames, const PretrainOptions& options,
                        const PretrainOutput& output);

}  // namespace nanotune::train
