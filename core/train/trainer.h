#pragma once
// The training loop: epochs of seeded, shuffled mini-batches through a Network
// restricted to a fine-tuning method, with progress (epoch, loss, ETA) on stderr.
// What a batch contains and how its loss is computed is the Objective's business,
// so the same loop serves supervised pretraining, ideal fine-tuning and the
// state-consistency losses (whose items are pairs of frames). The same loop runs
// data-parallel (a batch's shards, over MPI ranks or in one process) and resumes a
// checkpointed run (TrainerOptions::shards, world, resume; docs/scaling.md).

#include <chrono>
#include <cstdint>
#include <functional>
#include <map>
#include <memory>
#include <span>
#include <string>
#include <vector>

#include "core/nn/network.h"
#include "core/train/optimizer.h"
#include "core/util/mpi_world.h"
#include "core/util/training_order.h"

namespace nanotune::train {

class Objective {
 public:
  virtual ~Objective() = default;
  // Number of items an epoch goes through (frames, or pairs of frames).
  virtual int64_t items() const = 0;
  // Builds the network input for these items; `seed` drives any augmentation.
  // Called once per batch, before Loss for the same batch.
  virtual void MakeBatch(std::span<const int64_t> items, uint64_t seed, nn::Tensor* images) = 0;
  // Loss of the network's predictions for the last batch; writes dL/dpredictions.
  virtual double Loss(const nn::Tensor& predictions, nn::Tensor* grad) = 0;
};

enum class OptimizerKind { kAdam, kSgd };

struct TrainerOptions {
  int epochs = 5;
  int batch_size = 32;
  uint64_t seed = 0;  // shuffling, augmentation and dropout
  bool shuffle = true;
  int threads = 2;
  OptimizerKind optimizer = OptimizerKind::kAdam;
  AdamOptions adam;
  SgdOptions sgd;
  // The learning rate of each epoch (1-based), e.g. a cosine schedule; empty: the
  // optimizer's own lr throughout.
  std::function<double(int epoch)> lr_at_epoch;
  bool progress = true;  // one updating line on stderr
  std::string label = "train";

  // Data parallelism (core/train/shard_sum.h). Each batch is cut into `shards`
  // contiguous shards, each a forward and backward of its own (so batch norm
  // normalises by the shard's statistics, as PyTorch's DistributedDataParallel does
  // without SyncBatchNorm); their gradients, each scaled by its shard's share of the
  // batch, are summed in shard order before one optimizer step. The running statistics
  // are each shard's own during an epoch and are averaged in shard order at its end.
  // With `world`, the shards are spread over its ranks (shards >= ranks) and every rank
  // ends each step with the same parameters. The bits depend on `shards` only: not on
  // the ranks, nor the threads. shards = 1 without a world is the plain loop.
  int shards = 1;
  const MpiWorld* world = nullptr;

  // Continue a run (core/train/checkpoint.h): start at epoch epochs_done + 1, step
  // steps_done, with these Adam moments (Adam only).
  struct Resume {
    int epochs_done = 0;
    uint64_t steps_done = 0;
    std::map<std::string, Adam::Moments> adam;
  };
  const Resume* resume = nullptr;
};

struct EpochReport {
  int epoch = 0;        // 1-based
  double loss = 0.0;    // mean of the batch losses, weighted by batch size
  double seconds = 0.0;
  uint64_t steps_done = 0;              // training steps taken since the run began
  const Optimizer* optimizer = nullptr;  // its state after this epoch (for a checkpoint)
};

struct TrainResult {
  std::vector<EpochReport> epochs;
  double kept_bytes_per_frame = 0.0;  // what the forward kept for backward
  int64_t frames = 0;                 // network inputs processed (by this process's shards)
  double seconds = 0.0;
  int64_t steps = 0;                  // optimizer steps taken by this call
  double exchange_seconds = 0.0;      // summing the shards' gradients (MPI included)
  double wait_seconds = 0.0;          // MPI: waiting for the other ranks before the sum
};

// The training line a person watches: epoch, batch, running loss, elapsed and ETA,
// rewritten in place. Only on a terminal: in a pipe or a log, carriage returns would
// pile up into one unreadable line, and the epochs' losses are in the result anyway.
// Shared by this loop and the integer trainer's (quant/int_finetune.cc).
class EpochProgress {
 public:
  EpochProgress(bool wanted, std::string label, int epochs);
  // After batch `batch` (1-based) of `batches` in `epoch`; `fraction_done` of the whole
  // run's work is behind.
  void Batch(int epoch, int64_t batch, int64_t batches, double loss, double fraction_done);
  void EndEpoch();

 private:
  bool show_;
  std::string label_;
  int epochs_;
  std::chrono::steady_clock::time_point start_;
};

// Runs after each epoch; return false to stop early (e.g. a checkpointing caller).
using EpochCallback = std::function<bool(const EpochReport&)>;

// Trains `network` (configured with ConfigureTraining) on `objective`. Throws
// std::invalid_argument for impossible options (a learning rate that is not finite and
// > 0, betas outside [0, 1)) before any work, and std::runtime_error naming the epoch
// and batch as soon as a batch's loss or a trained parameter is not finite: the network
// is then unusable and must not be saved.
TrainResult Train(nn::Network& network, Objective& objective, const TrainerOptions& options,
                  const EpochCallback& on_epoch = {});

// The seed Train gives Objective::MakeBatch at training step `step`, and the item
// order of each epoch (shared with the integer trainer in quant/).
using ::nanotune::BatchSeed;
using ::nanotune::EpochOrder;

}  // namespace nanotune::train
