#pragma once
// What `finetune` and `compare` share: their fine-tuning and acquisition flags have the
// same names and meaning, so both turn them into library options here, once.

#include <stdexcept>
#include <string>

#include "core/data/acquisition.h"
#include "core/data/label_setup.h"
#include "core/nn/finetune_mode.h"
#include "core/train/finetune.h"

namespace nanotune::apps {

// The fine-tuning options common to both commands (method, labels, dt, lambda_sc,
// epochs, batch, lr, augmentation, shuffling, dropout, seed, threads).
template <typename Flags>
train::FineTuneOptions FineTuneOptionsFromFlags(const Flags& f) {
  train::FineTuneOptions options;
  options.method = nn::ParseFineTuneMode(f.method);
  options.labels = data::ParseLabelSetup(f.labels);
  options.dt_s = f.dt;
  options.lambda_sc = f.lambda_sc;
  options.epochs = f.epochs;
  options.batch_size = f.batch;
  options.lr = f.lr;
  options.augment = !f.no_augment;
  options.shuffle = !f.no_shuffle;
  options.dropout = !f.no_dropout;
  options.seed = f.seed;
  options.threads = f.threads;
  return options;
}

// --duration, --rate, --size, --gap, --folds and --seed as acquisition options; throws
// std::invalid_argument naming --fold when it is not one of the --folds.
template <typename Flags>
data::AcquisitionOptions AcquisitionFromFlags(const Flags& f) {
  if (f.fold < 0 || f.fold >= f.folds) {
    throw std::invalid_argument("--fold " + std::to_string(f.fold) + " is not in 0.." + std::to_string(f.folds - 1) +
                                " (--folds " + std::to_string(f.folds) + ")");
  }
  return {.duration_s = f.duration, .rate_hz = f.rate, .size = f.size, .gap_frames = f.gap, .folds = f.folds,
          .seed = f.seed};
}

}  // namespace nanotune::apps
