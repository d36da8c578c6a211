#pragma once
// What `finetune` and `compare` share: their fine-tuning and acquisition flags have the
// same names and meaning, so both turn them into library options here, once.

#include <cstdint>
#include <stdexcept>
#include <string>

#include <CLI/CLI.hpp>

#include "apps/nanotune/cli_util.h"
#include "core/data/acquisition.h"
#include "core/data/label_setup.h"
#include "core/nn/finetune_mode.h"
#include "core/train/finetune.h"

namespace nanotune::apps {

// The flags both commands take, with the paper's protocol as defaults (512 frames
// from a 128 s segment at 4 Hz, 5 epochs, state consistency over 2 s).
struct FineTuneFlags {
  std::string method = "all", labels = "t32+sc128";
  int size = 512, epochs = 5, batch = 32, threads = 2, fold = 0, folds = 3, gap = 100;
  double rate = 4.0, duration = 128.0, dt = 2.0, lr = 1e-3, lambda_sc = 1.0;
  uint64_t seed = 0;
  bool no_augment = false, no_shuffle = false, no_dropout = false;
};

inline void AddFineTuneFlags(CLI::App& app, FineTuneFlags& f) {
  app.add_option("--method", f.method, "Fine-tuning method: all, bn, fc, bias, bias_fc")->capture_default_str();
  app.add_option("--labels", f.labels, "Label setup: " + data::ValidLabelSetupNames())->capture_default_str();
  app.add_option("--size", f.size, "Fine-tune set size (frames)")->capture_default_str()->check(IntegerIn(1, 1000000));
  app.add_option("--rate", f.rate, "Acquisition rate in Hz")->capture_default_str()->check(PositiveAtMost(1000));
  app.add_option("--duration", f.duration, "Fine-tune segment duration in s")->capture_default_str()
      ->check(PositiveAtMost(86400));
  app.add_option("--dt", f.dt, "State-consistency time delta in s")->capture_default_str()->check(PositiveAtMost(3600));
  app.add_option("--epochs", f.epochs, "Epochs")->capture_default_str()->check(IntegerIn(1, 100000));
  app.add_option("--batch", f.batch, "Items per batch")->capture_default_str()->check(IntegerIn(1, 4096));
  app.add_option("--lr", f.lr, "Learning rate")->capture_default_str()->check(LearningRate());
  app.add_option("--lambda-sc", f.lambda_sc, "Weight of the state-consistency loss")->capture_default_str()
      ->check(RealIn(0, 1000));
  app.add_option("--fold", f.fold, "Which random segment (0-based) of --folds")->capture_default_str()
      ->check(IntegerIn(0, 999));
  app.add_option("--folds", f.folds, "Number of random segments drawn from --seed")->capture_default_str()
      ->check(IntegerIn(1, 1000));
  app.add_option("--gap", f.gap, "Frames discarded between fine-tune and test parts")->capture_default_str()
      ->check(IntegerIn(0, 1000000));
  AddSeedOption(app, f.seed, "Seed (segment, subsets, shuffling, augmentation)");
  AddThreadsOption(app, f.threads);
  app.add_flag("--no-augment", f.no_augment, "No augmentation");
  app.add_flag("--no-shuffle", f.no_shuffle, "Keep the fine-tune set in time order");
  app.add_flag("--no-dropout", f.no_dropout, "Disable dropout");
}

// The fine-tuning options common to both commands (method, labels, dt, lambda_sc,
// epochs, batch, lr, augmentation, shuffling, dropout, seed, threads).
inline train::FineTuneOptions FineTuneOptionsFromFlags(const FineTuneFlags& f) {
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
inline data::AcquisitionOptions AcquisitionFromFlags(const FineTuneFlags& f) {
  if (f.fold < 0 || f.fold >= f.folds) {
    throw std::invalid_argument("--fold " + std::to_string(f.fold) + " is not in 0.." + std::to_string(f.folds - 1) +
                                " (--folds " + std::to_string(f.folds) + ")");
  }
  return {.duration_s = f.duration, .rate_hz = f.rate, .size = f.size, .gap_frames = f.gap, .folds = f.folds,
          .seed = f.seed};
}

}  // namespace nanotune::apps
