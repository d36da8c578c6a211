#include "quant/int_finetune.h"

#include <chrono>
#include <cmath>
#include <cstdio>
#include <stdexcept>

#include "core/data/metrics.h"
#include "core/nn/onnx_io.h"
#include "quant/int/fixed_point.h"
#include "quant/int/int_trainer.h"
#include "quant/int/losses.h"
#include "quant/int_model_file.h"

namespace nanotune::quant {
namespace {

int32_t ToQ16(double v) { return static_cast<int32_t>(std::llround(v * 65536.0)); }
PoseQ16 ToQ16(const geometry::Pose4d& p) { return {ToQ16(p.x), ToQ16(p.y), ToQ16(p.z), ToQ16(p.phi)}; }

}  // namespace

IntModel QuantizeOnFlight(const nn::Model& model, const data::Flight& flight, std::span<const int> frames,
                          int max_frames) {
  std::vector<cv::Mat> calibration;
  const size_t count = std::min<size_t>(frames.size(), static_cast<size_t>(max_frames));
  for (size_t k = 0; k < count; ++k) calibration.push_back(flight.samples.at(frames[k * frames.size() / count]).image);
  return Quantize(model, calibration);
}

train::FineTuneReport FineTuneInt(IntModel& model, const nn::Model& float_model, const data::Flight& flight,
                                  std::span<const int> finetune_frames, const train::FineTuneOptions& options) {
  if (options.batch_norm != nn::BatchNormMode::kRunningStatistics) {
    throw std::invalid_argument("--bn batch is not available with --precision int8 (batch norm is folded into "
                                "the convolutions); use --bn running");
  }
  if (options.lambda_sc < 0) throw std::invalid_argument("lambda_sc must be >= 0");
  if (options.epochs < 0 || options.batch_size < 1) throw std::invalid_argument("epochs >= 0 and batch >= 1 needed");
  const train::FineTuneItems items = train::BuildFineTuneItems(flight, finetune_frames, options);
  train::FineTuneReport report;
  report.task_items = static_cast<int>(items.task.size());
  report.pairs = static_cast<int>(items.pairs.size());
  report.dt_s = items.pairs.empty() ? 0.0 : items.dt_s;
  report.notes = items.notes;
  IntTrainer trainer(&model, float_model.spec,
                     {.mode = options.method,
                      .dropout = options.dropout,
                      .dropout_seed = data::SeededRandom::DeriveSeed(options.seed, 3),
                      .threads = options.threads});
  const std::vector<LearningRates> rates = AdamLearningRates(trainer, model, float_model, options.lr);
  const int64_t n_items = static_cast<int64_t>(items.task.size() + items.pairs.size());
  const int64_t batches = (n_items + options.batch_size - 1) / options.batch_size;
  const int64_t lambda_q16 = std::llround(options.lambda_sc * 65536.0);
  using Clock = std::chrono::steady_clock;
  const auto start = Clock::now();
  train::FineTuneBatch batch;
  std::vector<TaskTargetQ> task;
  std::vector<PairQ> pairs;
  uint64_t step = 0;
  for (int epoch = 1; epoch <= options.epochs; ++epoch) {
    const auto epoch_start = Clock::now();
    const std::vector<int64_t> order = train::EpochOrder(n_items, options.seed, epoch, options.shuffle);
    double loss_sum = 0;
    for (int64_t b = 0; b < batches; ++b) {
      const int64_t begin = b * options.batch_size, end = std::min(n_items, begin + options.batch_size);
      const std::span<const int64_t> ids(order.data() + begin, end - begin);
      train::MakeFineTuneBatch(flight, items, ids, train::BatchSeed(options.seed, step), options.augment,
                               options.augmentation, &batch);
      const std::vector<uint8_t> images = FramesToBytes(batch.frames);
      const int n = static_cast<int>(batch.frames.size());
      const std::span<const int32_t> predictions = trainer.Forward(images, n, step);
      // Loss weights as the float objective's (core/train/finetune.cc), in Q30:
      // task: items / (batch_items * 4 * task_items), sc: lambda x the same with pairs.
      const int64_t batch_items = static_cast<int64_t>(ids.size());
      std::vector<int64_t> grad(predictions.size(), 0);
      LossAccumulator loss;
      task.clear();
      pairs.clear();
      for (const geometry::TaskTarget& t : batch.task) task.push_back({t.frame, ToQ16(t.target)});
      for (const geometry::PosePair& p : batch.pairs) {
        pairs.push_back({p.i, p.j, ToQ16(p.odometry_ij), ToQ16(p.subject_motion_ij)});
      }
      int64_t w_task = 0, w_sc = 0;
      if (!task.empty()) {
        w_task = static_cast<int64_t>(DivRound(int128{n_items} << 30, int128{batch_items} * 4 * items.task.size()));
        AddTaskLoss(predictions, task, w_task, grad, &loss);
      }
      if (!pairs.empty()) {
        w_sc = static_cast<int64_t>(
            DivRound((int128{n_items} * lambda_q16) << 14, int128{batch_items} * 4 * items.pairs.size()));
        AddStateConsistencyLoss(predictions, pairs, w_sc, grad, &loss);
      }
      trainer.Backward(grad, kLossGradientExponent);
      trainer.AdamStep(rates);
      // Reporting only (float is fine on this side): the same weighted loss as the float path.
      const double batch_loss = std::ldexp(static_cast<double>(loss.task_l1_sum_q16) * w_task +
                                               static_cast<double>(loss.sc_l1_sum_q16) * w_sc, -46);
      loss_sum += batch_loss * static_cast<double>(batch_items);
      report.training.frames += n;
      ++step;
      if (options.progress) {
        const double elapsed = std::chrono::duration<double>(Clock::now() - start).count();
        const double done = static_cast<double>((epoch - 1) * batches + b + 1) / (options.epochs * batches);
        std::fprintf(stderr, "\r%s [int8]: epoch %d/%d  batch %lld/%lld  loss %.4f  elapsed %.1fs  ETA %.1fs   ",
                     options.label.c_str(), epoch, options.epochs, static_cast<long long>(b + 1),
                     static_cast<long long>(batches), loss_sum / static_cast<double>(end), elapsed,
                     elapsed * (1.0 / done - 1.0));
      }
    }
    report.training.epochs.push_back(
        {epoch, loss_sum / static_cast<double>(n_items),
         std::chrono::duration<double>(Clock::now() - epoch_start).count()});
    if (options.progress) std::fprintf(stderr, "\n");
    if (options.on_epoch && !options.on_epoch(report.training.epochs.back())) break;
  }
  report.training.kept_bytes_per_frame = static_cast<double>(trainer.KeptBytesPerFrame());
  report.training.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  return report;
}

std::vector<geometry::Pose4d> PredictFramesInt(const IntModel& model, const data::Flight& flight,
                                               std::span<const int> frames, int threads) {
  std::vector<geometry::Pose4d> poses;
  constexpr size_t kChunk = 64;
  std::vector<cv::Mat> batch;
  for (size_t begin = 0; begin < frames.size(); begin += kChunk) {
    batch.clear();
    for (size_t k = begin; k < std::min(frames.size(), begin + kChunk); ++k) {
      batch.push_back(flight.samples.at(frames[k]).image);
    }
    const std::vector<int32_t> q = PredictQ16(model, FramesToBytes(batch), static_cast<int>(batch.size()), threads);
    for (size_t n = 0; n < batch.size(); ++n) {
      poses.push_back({q[n * 4] / 65536.0, q[n * 4 + 1] / 65536.0, q[n * 4 + 2] / 65536.0, q[n * 4 + 3] / 65536.0});
    }
  }
  return poses;
}

train::Evaluation EvaluateIntModel(const IntModel& model, const data::Flight& flight, std::span<const int> frames,
                                   int threads) {
  std::vector<geometry::Pose4d> labels;
  for (int frame : frames) {
    if (!flight.samples.at(frame).label) {
      throw std::invalid_argument("frame " + std::to_string(frame) + " of " + flight.name + " has no label");
    }
    labels.push_back(*flight.samples[frame].label);
  }
  const std::vector<geometry::Pose4d> predictions = PredictFramesInt(model, flight, frames, threads);
  return {data::ComputeRegressionMetrics(predictions, labels), data::CheckDegeneration(predictions, labels)};
}

IntModel LoadOrQuantize(const std::string& path, const data::Flight& flight, nn::Model* float_model) {
  if (path.size() > 4 && path.substr(path.size() - 4) == ".ntq") {
    IntModel model = LoadIntModel(path);
    *float_model = Dequantize(model, nn::FrontnetSpec());
    return model;
  }
  *float_model = nn::ImportOnnx(path);
  std::vector<int> frames(flight.samples.size());
  for (size_t i = 0; i < frames.size(); ++i) frames[i] = static_cast<int>(i);
  return QuantizeOnFlight(*float_model, flight, frames);
}

}  // namespace nanotune::quant
