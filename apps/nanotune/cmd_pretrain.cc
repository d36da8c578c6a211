// `nanotune pretrain`: Frontnet trained on a (simulated) flight, keeping the best
// validation epoch (core/train/pretrain.h; recipe in models/README.md). Under mpirun
// (or srun) the batches are shared over the ranks (docs/scaling.md).
#include <cstdio>
#include <iostream>
#include <memory>
#include <stdexcept>
#include <string>

#include "apps/nanotune/cli_util.h"
#include "apps/nanotune/command.h"
#include "core/nn/model_spec.h"
#include "core/nn/onnx_io.h"
#include "core/train/finetune.h"
#include "core/train/pretrain.h"
#include "core/train/shard_sum.h"
#include "core/util/atomic_file.h"
#include "core/util/mpi_world.h"

namespace nanotune::apps {
namespace {

struct PretrainFlags {
  std::string train, val, out, init, schedule = "cosine";
  train::PretrainOptions pretrain;
  bool no_augment = false, force = false, resume = false;
  int shards = 0;
};

int RunPretrain(const PretrainFlags& flags, const MpiWorld* world) {
  const PretrainFlags* opt = &flags;
  const bool root = world == nullptr || world->rank() == 0;
  train::PretrainOptions options = opt->pretrain;
  options.world = world;
  options.shards = opt->shards > 0 ? opt->shards : (world != nullptr ? world->size() : 1);
  if (world != nullptr) train::ShardsOfRank(options.shards, world->size(), world->rank());  // before loading
  options.augment = !opt->no_augment;
  options.schedule = opt->schedule == "cosine" ? train::LrSchedule::kCosine : train::LrSchedule::kConstant;
  train::PretrainOutput output{opt->out, opt->force, {}, opt->resume};
  CheckOutputIsNotAnInput(opt->out, {opt->train, opt->val, opt->init});
  CheckOutputIsNotAnInput(opt->out + ".json", {opt->train, opt->val, opt->init});
  CheckOutputIsNotAnInput(train::CheckpointPath(opt->out), {opt->train, opt->val, opt->init});
  if (root) train::CheckPretrainOutput(output);
  output.record_extra = {{"command", InvocationCommandLine()}, {"train", opt->train}, {"val", opt->val}};
  if (!opt->init.empty()) output.record_extra["init"] = opt->init;
  const data::Flight train_flight = LoadFlight(opt->train);
  const data::Flight val_flight = LoadFlight(opt->val);
  const std::vector<int> train_frames = train::LabelledFrames(train_flight);
  const std::vector<int> val_frames = train::LabelledFrames(val_flight);
  if (train_frames.empty()) throw std::invalid_argument(opt->train + " has no labelled frames");
  if (val_frames.empty()) throw std::invalid_argument(opt->val + " has no labelled frames");
  nn::Model initial = opt->init.empty() ? nn::InitModel(nn::FrontnetSpec(), options.seed) : nn::ImportOnnx(opt->init);
  if (!opt->init.empty()) train::CheckFiniteModel(initial, "--init " + opt->init);
  nn::Network network(std::move(initial));
  const train::PretrainResult result =
      train::Pretrain(network, train_flight, train_frames, val_flight, val_frames, options, output);
  if (!root) return 0;
  if (!result.complete) {
    std::printf("pretrain: stopped after epoch %d of %d as asked; continue with --resume (%s)\n",
                options.stop_after_epochs, options.epochs, train::CheckpointPath(opt->out).c_str());
    return 0;
  }
  std::printf("pretrain: best epoch %d of %d, validation MAE %.4f, %.0f training frames/s, %.0f s -> %s\n",
              result.best_epoch, options.epochs, result.best_val_mae, result.train_frames_per_second, result.seconds,
              opt->out.c_str());
  return 0;
}

CommandRunner SetupPretrain(CLI::App& app) {
  auto opt = std::make_shared<PretrainFlags>();
  train::PretrainOptions& p = opt->pretrain;
  app.add_option("--train", opt->train, "Training flight log")->required()->check(CLI::ExistingFile);
  app.add_option("--val", opt->val, "Validation flight log (best epoch is kept)")->required()->check(CLI::ExistingFile);
  app.add_option("--out", opt->out, "ONNX model to write (and OUT.json with the run's record)")->required();
  app.add_option("--epochs", p.epochs, "Epochs")->capture_default_str()->check(IntegerIn(1, 100000));
  app.add_option("--batch", p.batch_size, "Batch size")->capture_default_str()->check(IntegerIn(1, 4096));
  app.add_option("--lr", p.lr, "Adam learning rate (first epoch)")->capture_default_str()->check(LearningRate());
  app.add_option("--schedule", opt->schedule, "Learning-rate schedule over the epochs: cosine or constant")
      ->capture_default_str()->check(CLI::IsMember({"cosine", "constant"}));
  app.add_option("--min-lr-fraction", p.min_lr_fraction, "Cosine schedule: last epoch's lr as a fraction of --lr")
      ->capture_default_str()->check(RealIn(0.0, 1.0));
  AddSeedOption(app, p.seed, "Seed (initialisation, shuffling, augmentation, dropout)");
  AddThreadsOption(app, p.threads);
  app.add_option("--init", opt->init, "Start from this ONNX model instead of a fresh initialisation")
      ->check(CLI::ExistingFile);
  app.add_flag("--no-augment", opt->no_augment, "No photometric augmentation or flips");
  app.add_flag("--force", opt->force, "Overwrite --out and --out.json");
  app.add_option("--shards", opt->shards,
                 "Data-parallel shards of each batch (default: the MPI ranks, else 1); the same bits for any rank "
                 "count with the same shards; batch norm normalises each shard by its own statistics")
      ->check(IntegerIn(1, 4096));
  app.add_flag("--resume", opt->resume, "Continue the run whose checkpoint is --out.ckpt (written every epoch)");
  app.add_option("--stop-after-epochs", p.stop_after_epochs,
                 "Stop after this many epochs, keeping --out.ckpt as an interrupted run would (for tests)")
      ->check(IntegerIn(1, 100000));
  return [opt]() {
    // Opened first, so that every rank parses, checks and fails alike.
    const std::shared_ptr<MpiWorld> world = MpiWorld::OpenIfLaunched();
    if (world == nullptr || world->size() == 1) return RunPretrain(*opt, world.get());
    try {
      return RunPretrain(*opt, world.get());
    } catch (const std::exception& error) {
      // A rank that stops alone would leave the others waiting for it: end them all.
      std::cerr << "error (rank " + std::to_string(world->rank()) + "): " + error.what() + "\n";
      world->Abort(1);
    }
  };
}


NANOTUNE_REGISTER_COMMAND("pretrain", "Train Frontnet on a (simulated) flight, keeping the best validation epoch",
                          SetupPretrain);

}  // namespace
}  // namespace nanotune::apps
