#pragma once
// How the network trains: which fine-tuning method, batch-norm statistics, dropout.

#include <cstdint>

#include "core/nn/finetune_mode.h"

namespace nanotune::nn {

enum class BatchNormMode {
  kBatchStatistics,    // PyTorch train(): normalise by batch statistics, update running ones
  kRunningStatistics,  // PyTorch eval(): normalise by the running statistics
};

struct TrainingConfig {
  FineTuneMode mode = FineTuneMode::kAll;
  BatchNormMode batch_norm = BatchNormMode::kRunningStatistics;
  bool dropout = true;
  uint64_t dropout_seed = 0;
};

}  // namespace nanotune::nn
