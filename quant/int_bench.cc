#include "quant/int_bench.h"

#include <chrono>
#include <random>

#include "quant/int/int_trainer.h"
#include "quant/int/losses.h"
#include "quant/quantizer.h"

namespace nanotune::quant {

IntTrainingTiming TimeIntTraining(const nn::Model& float_model, nn::FineTuneMode mode, int batch, int frames,
                                  int epochs, int threads) {
  std::mt19937_64 rng(3);
  const nn::FeatureShape in = float_model.spec.input;
  std::vector<cv::Mat> pool;
  for (int k = 0; k < 64; ++k) {
    cv::Mat f(in.h, in.w, CV_8UC1);
    for (int i = 0; i < in.h * in.w; ++i) f.data[i] = static_cast<uint8_t>(rng() % 256);
    pool.push_back(f);
  }
  IntModel model = Quantize(float_model, std::vector<cv::Mat>(pool.begin(), pool.begin() + 8));
  IntTrainer trainer(&model, float_model.spec, {.mode = mode, .dropout = true, .dropout_seed = 1, .threads = threads});
  const std::vector<LearningRates> rates = AdamLearningRates(trainer, model, float_model, 1e-3);
  std::vector<TaskTargetQ> targets;
  IntTrainingTiming timing;
  uint64_t step = 0;
  auto run_epoch = [&]() {
    for (int begin = 0; begin < frames; begin += batch) {
      const int n = std::min(batch, frames - begin);
      std::vector<cv::Mat> frames_of_batch;
      targets.clear();
      for (int k = 0; k < n; ++k) {
        const int src = (begin + k) % 64;
        frames_of_batch.push_back(pool[src]);
        targets.push_back({k, {65536 + 1311 * src, 655 * (src - 32), 328 * (src % 9), 3277 * (src - 32)}});
      }
      const std::span<const int32_t> out = trainer.Forward(FramesToBytes(frames_of_batch), n, step++);
      std::vector<int64_t> grad(out.size(), 0);
      LossAccumulator loss;
      AddTaskLoss(out, targets, (int64_t{1} << 30) / (4 * n), grad, &loss);
      trainer.Backward(grad, kLossGradientExponent);
      trainer.AdamStep(rates);
    }
  };
  run_epoch();  // warm-up: allocations, caches
  const auto start = std::chrono::steady_clock::now();
  for (int e = 0; e < epochs; ++e) run_epoch();
  timing.seconds = std::chrono::duration<double>(std::chrono::steady_clock::now() - start).count();
  timing.frames = int64_t{frames} * epochs;
  timing.kept_bytes_per_frame = trainer.KeptBytesPerFrame();
  return timing;
}

}  // namespace nanotune::quant
