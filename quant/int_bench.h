#pragma once
// Host throughput of the integer training step, for `nanotune bench train
// --precision int8`: random frames and labels, like the float benchmark.

#include <cstdint>

#include "core/nn/finetune_mode.h"
#include "core/nn/model.h"

namespace nanotune::quant {

struct IntTrainingTiming {
  int64_t frames = 0;  // timed frames (after one warm-up epoch)
  double seconds = 0;
  int64_t kept_bytes_per_frame = 0;
};

IntTrainingTiming TimeIntTraining(const nn::Model& float_model, nn::FineTuneMode mode, int batch, int frames,
                                  int epochs, int threads);

}  // namespace nanotune::quant
