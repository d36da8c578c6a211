#include "quant/int_finetune.h"

#include <bit>
#include <chrono>
#include <cmath>
#include <stdexcept>

#include "core/data/frame_tensor.h"
#include "core/data/metrics.h"
#include "core/nn/onnx_io.h"
#include "core/train/trainer.h"
#include "core/util/mix64.h"
#include "core/util/training_order.h"
#include "quant/int/batch.h"
#include "quant/int/fixed_point.h"
#include "quant/int/ieee.h"
#include "quant/int/int_trainer.h"
#include "quant/int/losses.h"
#include "quant/int/trig.h"
#include "quant/int_model_file.h"

namespace nanotune::quant {
namespace {

// The host's side of the boundary to the integer library: the values it read (the
// log's poses and odometry as doubles, the options) handed over as IEEE bits, which
// the integer library turns into fixed point (quant/int/ieee.h: round to nearest,
// ties away from zero, the same Q16 as std::llround(v * 2^16)). No arithmetic here.
PoseQ16 PoseBits(const geometry::Pose4d& p, const std::string& what) {
  const auto q16 = [&](double v, const char* axis) {
    return Fixed32FromDoubleBits(std::bit_cast<uint64_t>(v), kPoseFractionBits, what + " " + axis);
  };
  return {q16(p.x, "x"), q16(p.y, "y"), q16(p.z, "z"), q16(p.phi, "phi")};
}

// PredictQ16 for flight frames, 64 at a time: 4 Q16 values a frame, in the order given.
std::vector<int32_t> PredictFramesQ16(const IntModel& model, const data::Flight& flight, std::span<const int> frames,
                                      int threads) {
  std::vector<int32_t> out;
  out.reserve(frames.size() * 4);
  constexpr size_t kChunk = 64;
  std::vector<cv::Mat> batch;
  for (size_t begin = 0; begin < frames.size(); begin += kChunk) {
    batch.clear();
    for (size_t k = begin; k < std::min(frames.size(), begin + kChunk); ++k) {
      batch.push_back(flight.samples.at(frames[k]).image);
    }
    const std::vector<int32_t> q = PredictQ16(model, FramesToBytes(batch), static_cast<int>(batch.size()), threads);
    out.insert(out.end(), q.begin(), q.end());
  }
  return out;
}

}  // namespace

FineTuneItemsQ ToItemsQ(const train::FineTuneItems& items) {
  FineTuneItemsQ q;
  for (const geometry::TaskTarget& t : items.task) {
    q.task.push_back({t.frame, PoseBits(t.target, "the target of frame " + std::to_string(t.frame))});
  }
  for (const geometry::PosePair& p : items.pairs) {
    const std::string pair = "pair " + std::to_string(p.i) + "-" + std::to_string(p.j);
    q.pairs.push_back({p.i, p.j, PoseBits(p.odometry_ij, "the odometry of " + pair),
                       PoseBits(p.subject_motion_ij, "the subject motion of " + pair)});
  }
  return q;
}

AugmentationOptionsQ ToAugmentationOptionsQ(const data::AugmentationOptions& o) {
  const auto q16 = [](double v, const char* what) {
    return Fixed32FromDoubleBits(std::bit_cast<uint64_t>(v), 16, std::string("augmentation ") + what);
  };
  const auto threshold = [](double p, const char* what) {
    return BernoulliThreshold53(std::bit_cast<uint64_t>(p), std::string("augmentation ") + what);
  };
  const data::PhotometricOptions& p = o.photometric_options;
  return {.photometric = o.photometric,
          .photometric_options = {.exposure_gain_min_q16 = q16(p.exposure_gain_min, "exposure_gain_min"),
                                  .exposure_gain_max_q16 = q16(p.exposure_gain_max, "exposure_gain_max"),
                                  .contrast_min_q16 = q16(p.contrast_min, "contrast_min"),
                                  .contrast_max_q16 = q16(p.contrast_max, "contrast_max"),
                                  .noise_sigma_min_q16 = q16(p.noise_sigma_min, "noise_sigma_min"),
                                  .noise_sigma_max_q16 = q16(p.noise_sigma_max, "noise_sigma_max"),
                                  .blur_threshold53 = threshold(p.blur_probability, "blur_probability"),
                                  .blur_kernel = p.blur_kernel,
                                  .vignetting_threshold53 = threshold(p.vignetting_probability, "vignetting_probability"),
                                  .vignetting_strength_max_q16 = q16(p.vignetting_strength_max, "vignetting_strength_max")},
          .flip_threshold53 = threshold(o.flip_probability, "flip_probability"),
          .reverse_threshold53 = threshold(o.reverse_probability, "reverse_probability")};
}

FrameSet FlightFrameSet(const data::Flight& flight, const FineTuneItemsQ& items, std::vector<cv::Mat>* copies) {
  FrameSet set{std::vector<const uint8_t*>(flight.samples.size(), nullptr), data::kFrameHeight, data::kFrameWidth};
  copies->reserve(flight.samples.size());
  const auto add = [&](int index) {
    if (set.frames.at(index) != nullptr) return;
    const cv::Mat& image = flight.samples[index].image;
    data::CheckFrame(image, "frame " + std::to_string(index) + " of " + flight.name);
    if (image.isContinuous()) {
      set.frames[index] = image.data;
    } else {
      copies->push_back(image.clone());
      set.frames[index] = copies->back().data;
    }
  };
  for (const TaskTargetQ& t : items.task) add(t.row);
  for (const PairQ& p : items.pairs) {
    add(p.i);
    add(p.j);
  }
  return set;
}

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
  train::FineTuneItems items = train::BuildFineTuneItems(flight, finetune_frames, options);
  FineTuneItemsQ items_q = ToItemsQ(items);
  const std::vector<data::NearestTarget> nearest = train::PlanCarriedErrors(flight, finetune_frames, options, &items);
  if (!nearest.empty()) {
    // The float path's step (train::FineTune) on the integer model's own start predictions.
    const std::vector<int32_t> start = PredictFramesQ16(model, flight, finetune_frames, options.threads);
    const auto at = [&](int k) { return PoseQ16{start[k * 4], start[k * 4 + 1], start[k * 4 + 2], start[k * 4 + 3]}; };
    for (const data::NearestTarget& n : nearest) {
      const PoseQ16 carried = CarriedTargetQ(at(n.frame), at(n.source), items_q.task[n.target].target);
      items_q.task.push_back({finetune_frames[n.frame], carried});
    }
  }
  train::FineTuneReport report;
  report.task_items = static_cast<int>(items_q.task.size());
  report.pairs = static_cast<int>(items.pairs.size());
  report.dt_s = items.pairs.empty() ? 0.0 : items.dt_s;
  report.notes = items.notes;
  IntTrainer trainer(&model, float_model.spec,
                     {.mode = options.method,
                      .dropout = options.dropout,
                      .dropout_seed = MixSeed(options.seed, 3),  // data::SeededRandom::DeriveSeed
                      .threads = options.threads});
  const std::vector<LearningRates> rates = AdamLearningRates(trainer, model, float_model, options.lr);
  std::vector<cv::Mat> frame_copies;
  const FrameSet frames = FlightFrameSet(flight, items_q, &frame_copies);
  const AugmentationOptionsQ augmentation = ToAugmentationOptionsQ(options.augmentation);
  const int64_t lambda_q16 = FixedFromDoubleBits(std::bit_cast<uint64_t>(options.lambda_sc), 16, "lambda_sc");
  const int64_t n_items = items_q.size();
  const int64_t batches = (n_items + options.batch_size - 1) / options.batch_size;
  using Clock = std::chrono::steady_clock;
  const auto start = Clock::now();
  train::EpochProgress progress(options.progress, options.label + " [int8]", options.epochs);
  BatchQ batch;
  uint64_t step = 0;
  for (int epoch = 1; epoch <= options.epochs; ++epoch) {
    const auto epoch_start = Clock::now();
    const std::vector<int64_t> order = EpochOrder(n_items, options.seed, epoch, options.shuffle);
    double loss_sum = 0;
    for (int64_t b = 0; b < batches; ++b) {
      const int64_t begin = b * options.batch_size, end = std::min(n_items, begin + options.batch_size);
      const std::span<const int64_t> ids(order.data() + begin, end - begin);
      MakeBatchQ(frames, items_q, ids, BatchSeed(options.seed, step), options.augment, augmentation,
                 options.threads, &batch);
      const int n = batch.frames;
      const std::span<const int32_t> predictions = trainer.Forward(batch.images, n, step);
      const int64_t batch_items = static_cast<int64_t>(ids.size());
      std::vector<int64_t> grad(predictions.size(), 0);
      LossAccumulator loss;
      const LossWeightsQ30 weights = BatchLossWeights(items_q, batch, batch_items, lambda_q16);
      const int64_t w_task = weights.task, w_sc = weights.state_consistency;
      if (!batch.task.empty()) AddTaskLoss(predictions, batch.task, w_task, grad, &loss);
      if (!batch.pairs.empty()) AddStateConsistencyLoss(predictions, batch.pairs, w_sc, grad, &loss);
      trainer.Backward(grad, kLossGradientExponent);
      trainer.AdamStep(rates);
      // Reporting only (float is fine on this side): the same weighted loss as the float path.
      const double batch_loss = std::ldexp(static_cast<double>(loss.task_l1_sum_q16) * w_task +
                                               static_cast<double>(loss.sc_l1_sum_q16) * w_sc, -46);
      loss_sum += batch_loss * static_cast<double>(batch_items);
      report.training.frames += n;
      ++step;
      progress.Batch(epoch, b + 1, batches, loss_sum / static_cast<double>(end),
                     static_cast<double>((epoch - 1) * batches + b + 1) / (options.epochs * batches));
    }
    report.training.epochs.push_back(
        {epoch, loss_sum / static_cast<double>(n_items),
         std::chrono::duration<double>(Clock::now() - epoch_start).count()});
    progress.EndEpoch();
    if (options.on_epoch && !options.on_epoch(report.training.epochs.back())) break;
  }
  report.training.kept_bytes_per_frame = static_cast<double>(trainer.KeptBytesPerFrame());
  report.training.seconds = std::chrono::duration<double>(Clock::now() - start).count();
  return report;
}

std::vector<geometry::Pose4d> PredictFramesInt(const IntModel& model, const data::Flight& flight,
                                               std::span<const int> frames, int threads) {
  const std::vector<int32_t> q = PredictFramesQ16(model, flight, frames, threads);
  std::vector<geometry::Pose4d> poses;
  for (size_t n = 0; n < frames.size(); ++n) {
    poses.push_back({q[n * 4] / 65536.0, q[n * 4 + 1] / 65536.0, q[n * 4 + 2] / 65536.0, q[n * 4 + 3] / 65536.0});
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
