#include "core/train/trainer.h"

#include <unistd.h>

#include <chrono>
#include <cmath>
#include <cstdio>
#include <random>
#include <stdexcept>

#include "core/util/mix64.h"

namespace nanotune::train {

std::vector<int64_t> EpochOrder(int64_t items, uint64_t seed, int epoch, bool shuffle) {
  std::vector<int64_t> order(items);
  for (int64_t i = 0; i < items; ++i) order[i] = i;
  if (!shuffle) return order;
  // Fisher-Yates with our own index draw: std::shuffle's use of the engine is
  // library-specific, this is the same everywhere.
  std::mt19937_64 rng(MixSeed(seed, static_cast<uint64_t>(epoch)));
  for (int64_t i = items - 1; i > 0; --i) {
    const int64_t j = static_cast<int64_t>(rng() % static_cast<uint64_t>(i + 1));
    std::swap(order[i], order[j]);
  }
  return order;
}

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

void PrintProgress(const TrainerOptions& options, int epoch, int64_t done, int64_t total,
                   double loss, double elapsed, double total_work_done_fraction) {
  const double eta = total_work_done_fraction > 0 ? elapsed * (1.0 / total_work_done_fraction - 1.0) : 0.0;
  std::fprintf(stderr, "\r%s: epoch %d/%d  batch %lld/%lld  loss %.4f  elapsed %.1fs  ETA %.1fs   ",
               options.label.c_str(), epoch, options.epochs, static_cast<long long>(done),
               static_cast<long long>(total), loss, elapsed, eta);
  std::fflush(stderr);
}

}  // namespace

TrainResult Train(nn::Network& network, Objective& objective, const TrainerOptions& options,
                  const EpochCallback& on_epoch) {
  if (options.epochs < 0) throw std::invalid_argument("epochs must be >= 0, got " + std::to_string(options.epochs));
  if (options.batch_size < 1) {
    throw std::invalid_argument("batch size must be >= 1, got " + std::to_string(options.batch_size));
  }
  CheckOptions(options);
  const int64_t items = objective.items();
  if (items < 1) throw std::invalid_argument("training set is empty");
  network.set_threads(options.threads);
  // Progress lines are for a person at a terminal; in a pipe or a log they would be a
  // wall of carriage returns.
  const bool show_progress = options.progress && isatty(fileno(stderr));
  auto optimizer = MakeOptimizer(options);
  const int64_t batches = (items + options.batch_size - 1) / options.batch_size;
  using Clock = std::chrono::steady_clock;
  const auto start = Clock::now();
  TrainResult result;
  nn::Tensor images, grad;
  uint64_t step = 0;
  for (int epoch = 1; epoch <= options.epochs; ++epoch) {
    const auto epoch_start = Clock::now();
    if (options.lr_at_epoch) optimizer->set_lr(options.lr_at_epoch(epoch));
    const std::vector<int64_t> order = EpochOrder(items, options.seed, epoch, options.shuffle);
    double loss_sum = 0.0;
    for (int64_t b = 0; b < batches; ++b) {
      const int64_t begin = b * options.batch_size;
      const int64_t end = std::min(items, begin + options.batch_size);
      std::span<const int64_t> batch(order.data() + begin, end - begin);
      objective.MakeBatch(batch, BatchSeed(options.seed, step), &images);
      const nn::Tensor predictions = network.TrainingForward(images, step);
      const double loss = objective.Loss(predictions, &grad);
      if (!std::isfinite(loss)) ThrowDiverged(options, epoch, b, batches, "the loss is " + std::to_string(loss));
      loss_sum += loss * static_cast<double>(batch.size());
      network.Backward(grad);
      const std::vector<nn::TrainedParameter> parameters = network.TrainedParameters();
      optimizer->Step(parameters);
      if (const std::string bad = FirstNonFiniteParameter(parameters); !bad.empty()) {
        ThrowDiverged(options, epoch, b, batches, "parameter '" + bad + "' is no longer finite");
      }
      result.frames += images.shape().n;
      result.kept_bytes_per_frame = network.KeptBytesPerFrame();
      ++step;
      if (show_progress) {
        const double elapsed = std::chrono::duration<double>(Clock::now() - start).count();
        const double fraction = static_cast<double>((epoch - 1) * batches + b + 1) /
                                static_cast<double>(options.epochs * batches);
        PrintProgress(options, epoch, b + 1, batches, loss_sum / static_cast<double>(end), elapsed,
                      fraction);
      }
    }
    EpochReport report{epoch, loss_sum / static_cast<double>(items),
                       std::chrono::duration<double>(Clock::now() - epoch_start).count()};
    result.epochs.push_back(report);
    if (show_progress) std::fprintf(stderr, "\n");
    if (on_epoch && !on_epoch(report)) break;
  }
  result.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  return result;
}

}  // namespace nanotune::train
