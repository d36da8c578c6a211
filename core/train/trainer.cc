#include "core/train/trainer.h"

#include <unistd.h>

#include <algorithm>
#include <chrono>
#include <cmath>
#include <cstdio>
#include <random>
#include <stdexcept>
#include <utility>

#include "core/train/shard_sum.h"
#include "core/util/mix64.h"

namespace nanotune::train {

namespace {

std::unique_ptr<Optimizer> MakeOptimizer(const TrainerOptions& options) {
  if (options.optimizer == OptimizerKind::kSgd) return std::make_unique<Sgd>(options.sgd);
  AdamOptions adam = options.adam;
  adam.threads = options.threads;
  return std::make_unique<Adam>(adam);
}

double LearningRate(const TrainerOptions& options) {
  return options.optimizer == OptimizerKind::kSgd ? options.sgd.lr : options.adam.lr;
}

// Stops a run whose loss or parameters are no longer finite: continuing would only
// spread NaN through the model, and a caller that saves the result must not save it.
[[noreturn]] void ThrowDiverged(const TrainerOptions& options, int epoch, int64_t batch, int64_t batches,
                                const std::string& what) {
  char where[96];
  std::snprintf(where, sizeof where, "epoch %d, batch %lld of %lld", epoch, static_cast<long long>(batch + 1),
                static_cast<long long>(batches));
  throw std::runtime_error(options.label + " diverged at " + where + ": " + what +
                           "; the run was stopped and nothing was saved (try a smaller learning rate than " +
                           std::to_string(LearningRate(options)) + ", or check the model and labels)");
}

// Whether every value is finite. v - v is 0 for a finite value and NaN for an infinite
// or NaN one, so one branch-free sum, which the compiler vectorises, tells: this runs
// after every step, over every trained parameter.
bool AllFinite(const float* v, int64_t n) {
  float zero = 0.0f;
#pragma omp simd reduction(+ : zero)
  for (int64_t i = 0; i < n; ++i) zero += v[i] - v[i];
  return zero == 0.0f;
}

// The name of the first trained parameter holding a non-finite value, or "".
std::string FirstNonFiniteParameter(const std::vector<nn::TrainedParameter>& parameters) {
  for (const nn::TrainedParameter& p : parameters) {
    if (!AllFinite(p.value->data(), p.value->size())) return p.name;
  }
  return {};
}

void CheckOptions(const TrainerOptions& options) {
  const double lr = LearningRate(options);
  if (!(std::isfinite(lr) && lr > 0.0)) {
    throw std::invalid_argument("learning rate must be a finite number > 0, got " + std::to_string(lr));
  }
  const AdamOptions& a = options.adam;
  if (options.optimizer == OptimizerKind::kAdam &&
      !(a.beta1 >= 0.0 && a.beta1 < 1.0 && a.beta2 >= 0.0 && a.beta2 < 1.0 && a.eps > 0.0 && std::isfinite(a.eps))) {
    throw std::invalid_argument("Adam needs betas in [0, 1) and a finite eps > 0, got betas " +
                                std::to_string(a.beta1) + ", " + std::to_string(a.beta2) + " and eps " +
                                std::to_string(a.eps));
  }
  if (options.optimizer == OptimizerKind::kSgd && !(options.sgd.momentum >= 0.0 && options.sgd.momentum < 1.0)) {
    throw std::invalid_argument("SGD momentum must be in [0, 1), got " + std::to_string(options.sgd.momentum));
  }
}

// The networks of this process's shards: the caller's for the first, copies for the
// others (each keeps its shard's running statistics; the trained parameters are the
// same in all after every step).
class ShardNetworks {
 public:
  ShardNetworks(nn::Network& first, int count, int threads) : threads_(threads) {
    networks_.push_back(&first);
    copies_.reserve(static_cast<size_t>(count - 1));
    for (int k = 1; k < count; ++k) {
      copies_.push_back(MakeCopy(first.model(), first.training_config()));
      networks_.push_back(&copies_.back());
    }
  }

  int count() const { return static_cast<int>(networks_.size()); }
  nn::Network& operator[](int k) { return *networks_[k]; }

  // Every network becomes `model` (the combined running statistics).
  void Reset(const nn::Model& model) {
    const nn::TrainingConfig config = networks_[0]->training_config();
    for (nn::Network* network : networks_) *network = MakeCopy(model, config);
  }

  // The first network's trained parameters (just stepped) into the others.
  void CopyParametersFromFirst() {
    const std::vector<nn::TrainedParameter> first = networks_[0]->TrainedParameters();
    for (int k = 1; k < count(); ++k) {
      const std::vector<nn::TrainedParameter> other = networks_[k]->TrainedParameters();
      for (size_t p = 0; p < first.size(); ++p) {
        std::copy_n(first[p].value->data(), first[p].value->size(), other[p].value->data());
      }
    }
  }

 private:
  nn::Network MakeCopy(const nn::Model& model, const nn::TrainingConfig& config) const {
    nn::Network network(model);
    network.ConfigureTraining(config);
    network.set_threads(threads_);
    return network;
  }

  int threads_;
  std::vector<nn::Network*> networks_;
  std::vector<nn::Network> copies_;  // reserved up front: pointers into it stay valid
};

int64_t TrainedSize(const std::vector<nn::TrainedParameter>& parameters) {
  int64_t size = 0;
  for (const nn::TrainedParameter& p : parameters) size += p.value->size();
  return size;
}

// The running statistics of every layer that has them, one after the other.
template <typename Model, typename Visit>
void ForEachRunningStatistic(Model& model, Visit&& visit) {
  for (auto& layer : model.layers) {
    visit(layer.running_mean);
    visit(layer.running_var);
  }
}

// The shards' running statistics, averaged in shard order (each scaled by 1/shards,
// then summed), become every network's.
void CombineRunningStatistics(ShardNetworks& networks, int shards, const MpiWorld* world) {
  int64_t length = 0;
  ForEachRunningStatistic(networks[0].model(), [&](const nn::Tensor& t) { length += t.size(); });
  const float weight = 1.0f / static_cast<float>(shards);
  std::vector<float> local;
  local.reserve(static_cast<size_t>(length * networks.count()));
  for (int k = 0; k < networks.count(); ++k) {
    ForEachRunningStatistic(networks[k].model(), [&](const nn::Tensor& t) {
      for (int64_t i = 0; i < t.size(); ++i) local.push_back(weight * t[i]);
    });
  }
  const std::vector<float> mean = SumInShardOrder(local, length, shards, world);
  nn::Model combined = networks[0].model();
  size_t at = 0;
  ForEachRunningStatistic(combined, [&](nn::Tensor& t) {
    std::copy_n(mean.data() + at, t.size(), t.data());
    at += static_cast<size_t>(t.size());
  });
  networks.Reset(combined);
}

// One optimizer step on `batch` over this process's shards; returns the sum over the
// batch's items of their loss (the shards' mean losses times their sizes).
class ShardedStep {
 public:
  ShardedStep(ShardNetworks& networks, Objective& objective, const TrainerOptions& options, ShardRange local)
      : networks_(networks), objective_(objective), options_(options), local_(local),
        exchange_(options.shards > 1 || options.world != nullptr) {}

  double Run(std::span<const int64_t> batch, uint64_t step, Optimizer& optimizer, int epoch, int64_t b,
             int64_t batches, TrainResult& result) {
    const int shards = options_.shards;
    const int64_t length = exchange_ ? TrainedSize(networks_[0].TrainedParameters()) : 0;
    std::vector<double> losses(static_cast<size_t>(local_.count()), 0.0);
    gradients_.assign(static_cast<size_t>(length * local_.count()), 0.0f);
    for (int k = 0; k < local_.count(); ++k) {
      const RowRange rows = RowsOfShard(static_cast<int64_t>(batch.size()), shards, local_.begin + k);
      if (rows.count() == 0) continue;  // a last batch smaller than the shards: adds zeros
      objective_.MakeBatch(batch.subspan(rows.begin, rows.count()), BatchSeed(options_.seed, step), &images_);
      // Each shard its own dropout masks (the mask depends on the row within the input).
      const uint64_t dropout_step = shards > 1 ? step * shards + (local_.begin + k) : step;
      const nn::Tensor predictions = networks_[k].TrainingForward(images_, dropout_step);
      const double loss = objective_.Loss(predictions, &grad_);
      if (!exchange_ && !std::isfinite(loss)) {
        ThrowDiverged(options_, epoch, b, batches, "the loss is " + std::to_string(loss));
      }
      if (shards > 1) {
        // The loss is the batch's mean: the shard's mean weighs its share of the batch.
        const float share = static_cast<float>(static_cast<double>(rows.count()) / static_cast<double>(batch.size()));
        for (int64_t i = 0; i < grad_.size(); ++i) grad_[i] *= share;
      }
      networks_[k].Backward(grad_);
      result.frames += images_.shape().n;
      losses[k] = loss * static_cast<double>(rows.count());
      if (exchange_) Pack(networks_[k].TrainedParameters(), gradients_.data() + k * length);
    }
    double loss_sum = losses.empty() ? 0.0 : losses[0];
    if (exchange_) {
      using Clock = std::chrono::steady_clock;
      if (options_.world != nullptr && options_.world->size() > 1) {
        // Measured apart: waiting for the slowest rank is load imbalance, not transfer.
        const auto wait_start = Clock::now();
        options_.world->Barrier();
        result.wait_seconds += std::chrono::duration<double>(Clock::now() - wait_start).count();
      }
      const auto start = Clock::now();
      const std::vector<double> all = options_.world != nullptr ? options_.world->AllGather(losses) : losses;
      const std::vector<float> sum = SumInShardOrder(gradients_, length, shards, options_.world);
      result.exchange_seconds += std::chrono::duration<double>(Clock::now() - start).count();
      loss_sum = 0.0;
      for (double loss : all) loss_sum += loss;  // in shard order: the same on every rank
      if (!std::isfinite(loss_sum)) {
        ThrowDiverged(options_, epoch, b, batches, "the loss is " + std::to_string(loss_sum));
      }
      Unpack(sum.data(), networks_[0].TrainedParameters());
    }
    const std::vector<nn::TrainedParameter> parameters = networks_[0].TrainedParameters();
    optimizer.Step(parameters);
    if (const std::string bad = FirstNonFiniteParameter(parameters); !bad.empty()) {
      ThrowDiverged(options_, epoch, b, batches, "parameter '" + bad + "' is no longer finite");
    }
    networks_.CopyParametersFromFirst();
    result.kept_bytes_per_frame = networks_[0].KeptBytesPerFrame();
    return loss_sum;
  }

 private:
  static void Pack(const std::vector<nn::TrainedParameter>& parameters, float* out) {
    for (const nn::TrainedParameter& p : parameters) out = std::copy_n(p.grad->data(), p.grad->size(), out);
  }
  static void Unpack(const float* in, const std::vector<nn::TrainedParameter>& parameters) {
    for (const nn::TrainedParameter& p : parameters) {
      // A network whose shards were all empty so far (batches smaller than the shards)
      // has run no backward: its gradients take their shape here.
      if (p.grad->size() != p.value->size()) p.grad->Resize(p.value->shape());
      std::copy_n(in, p.grad->size(), p.grad->data());
      in += p.grad->size();
    }
  }

  ShardNetworks& networks_;
  Objective& objective_;
  const TrainerOptions& options_;
  ShardRange local_;
  bool exchange_;  // shards' gradients are summed (else the one network's are used as they are)
  nn::Tensor images_, grad_;
  std::vector<float> gradients_;
};

ShardRange LocalShards(const TrainerOptions& options) {
  if (options.shards < 1) throw std::invalid_argument("shards must be >= 1, got " + std::to_string(options.shards));
  if (options.world == nullptr) return {0, options.shards};
  return ShardsOfRank(options.shards, options.world->size(), options.world->rank());
}

std::unique_ptr<Optimizer> MakeResumedOptimizer(const TrainerOptions& options) {
  std::unique_ptr<Optimizer> optimizer = MakeOptimizer(options);
  if (options.resume != nullptr) {
    auto* adam = dynamic_cast<Adam*>(optimizer.get());
    if (adam == nullptr) throw std::invalid_argument("resuming a run is implemented for Adam only");
    adam->set_moments(options.resume->adam);
  }
  return optimizer;
}

}  // namespace

EpochProgress::EpochProgress(bool wanted, std::string label, int epochs)
    : show_(wanted && isatty(fileno(stderr))),
      label_(std::move(label)),
      epochs_(epochs),
      start_(std::chrono::steady_clock::now()) {}

void EpochProgress::Batch(int epoch, int64_t batch, int64_t batches, double loss, double fraction_done) {
  if (!show_) return;
  const double elapsed = std::chrono::duration<double>(std::chrono::steady_clock::now() - start_).count();
  const double eta = fraction_done > 0 ? elapsed * (1.0 / fraction_done - 1.0) : 0.0;
  std::fprintf(stderr, "\r%s: epoch %d/%d  batch %lld/%lld  loss %.4f  elapsed %.1fs  ETA %.1fs   ", label_.c_str(),
               epoch, epochs_, static_cast<long long>(batch), static_cast<long long>(batches), loss, elapsed, eta);
  std::fflush(stderr);
}

void EpochProgress::EndEpoch() {
  if (show_) std::fprintf(stderr, "\n");
}

TrainResult Train(nn::Network& network, Objective& objective, const TrainerOptions& options,
                  const EpochCallback& on_epoch) {
  if (options.epochs < 0) throw std::invalid_argument("epochs must be >= 0, got " + std::to_string(options.epochs));
  if (options.batch_size < 1) {
    throw std::invalid_argument("batch size must be >= 1, got " + std::to_string(options.batch_size));
  }
  CheckOptions(options);
  const ShardRange local = LocalShards(options);
  const int64_t items = objective.items();
  if (items < 1) throw std::invalid_argument("training set is empty");
  network.set_threads(options.threads);
  EpochProgress progress(options.progress, options.label, options.epochs);
  ShardNetworks networks(network, local.count(), options.threads);
  ShardedStep sharded_step(networks, objective, options, local);
  const bool sharded = options.shards > 1 || options.world != nullptr;
  auto optimizer = MakeResumedOptimizer(options);
  const int64_t batches = (items + options.batch_size - 1) / options.batch_size;
  using Clock = std::chrono::steady_clock;
  const auto start = Clock::now();
  TrainResult result;
  const int first_epoch = options.resume != nullptr ? options.resume->epochs_done + 1 : 1;
  uint64_t step = options.resume != nullptr ? options.resume->steps_done : 0;
  for (int epoch = first_epoch; epoch <= options.epochs; ++epoch) {
    const auto epoch_start = Clock::now();
    if (options.lr_at_epoch) optimizer->set_lr(options.lr_at_epoch(epoch));
    const std::vector<int64_t> order = EpochOrder(items, options.seed, epoch, options.shuffle);
    double loss_sum = 0.0;
    for (int64_t b = 0; b < batches; ++b) {
      const int64_t begin = b * options.batch_size;
      const int64_t end = std::min(items, begin + options.batch_size);
      std::span<const int64_t> batch(order.data() + begin, end - begin);
      loss_sum += sharded_step.Run(batch, step, *optimizer, epoch, b, batches, result);
      ++step;
      ++result.steps;
      progress.Batch(epoch, b + 1, batches, loss_sum / static_cast<double>(end),
                     static_cast<double>((epoch - first_epoch) * batches + b + 1) /
                         static_cast<double>((options.epochs - first_epoch + 1) * batches));
    }
    if (sharded) CombineRunningStatistics(networks, options.shards, options.world);
    EpochReport report{epoch, loss_sum / static_cast<double>(items),
                       std::chrono::duration<double>(Clock::now() - epoch_start).count(), step, optimizer.get()};
    result.epochs.push_back(report);
    progress.EndEpoch();
    if (on_epoch && !on_epoch(report)) break;
  }
  result.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  return result;
}

}  // namespace nanotune::train
