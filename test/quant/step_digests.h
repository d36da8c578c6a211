#pragma once
// Three training steps of every method from a random integer model, as one 64-bit
// digest per method: what the level test (test/quant/trainer_test.cc) compares across
// x86 levels and what the RISC-V driver (test/quant/riscv/) prints under qemu-riscv64.
// Integer only (std::mt19937_64 is specified bit for bit), so every CPU gives the same.

#include <cstdint>
#include <map>
#include <random>
#include <string>
#include <vector>

#include "core/nn/finetune_mode.h"
#include "core/nn/model_spec.h"
#include "core/util/mix64.h"
#include "quant/int/int_trainer.h"
#include "test/quant/random_int_model.h"

namespace nanotune::quant::testing {

inline std::vector<uint8_t> RandomImages(const IntModel& model, int n, uint64_t seed) {
  std::mt19937_64 rng(seed);
  std::vector<uint8_t> images(n * model.input_count());
  for (auto& v : images) v = static_cast<uint8_t>(rng());
  return images;
}

inline std::vector<LearningRates> Rates(const IntTrainer& trainer, const IntModel& model) {
  std::vector<LearningRates> rates;
  for (const TrainedTensor& t : trainer.trained()) {
    const Stage& s = model.stages[t.stage];
    const int64_t row = t.role == TensorRole::kWeight ? s.taps() : 1;
    rates.push_back({std::vector<int64_t>(s.out_c, int64_t{50} << 16), row});
  }
  return rates;
}

// Three steps of training from the random model; returns the trained model.
inline IntModel TrainSteps(nn::FineTuneMode mode, int threads, std::vector<int32_t>* predictions = nullptr,
                           const nn::ModelSpec& spec = SmallSpec(), bool dropout = true) {
  IntModel model = RandomIntModel(spec, 31);
  IntTrainer trainer(&model, spec, {.mode = mode, .dropout = dropout, .dropout_seed = 5, .threads = threads});
  const std::vector<LearningRates> rates = Rates(trainer, model);
  for (uint64_t step = 0; step < 3; ++step) {
    const std::vector<uint8_t> images = RandomImages(model, 5, 100 + step);
    const std::span<const int32_t> out = trainer.Forward(images, 5, step);
    std::vector<int64_t> grad(out.size());
    for (size_t k = 0; k < out.size(); ++k) grad[k] = (out[k] > 1000 ? 1 : -1) * (int64_t{1} << 30);  // L1 to 1000
    trainer.Backward(grad, -40);
    trainer.AdamStep(rates);
    if (predictions) predictions->assign(out.begin(), out.end());
  }
  return model;
}

// Frontnet's first stages at a quarter of its size: rows long enough for every vector
// width and tail of the level kernels.
inline nn::ModelSpec WideSpec() {
  nn::ModelSpecBuilder b("wide", {1, 24, 40});
  b.Conv2d("c0", 8, 5, 2, 2, false).BatchNorm2d("b0").ReLU("r0").MaxPool2d("p0", 2, 2);
  b.Conv2d("c1", 16, 3, 1, 1, false).BatchNorm2d("b1").ReLU("r1");
  b.Conv2d("c2", 16, 3, 2, 1, false).BatchNorm2d("b2").ReLU("r2");
  b.Flatten("flatten").Dropout("dropout", 0.5f).Linear("fc", 4, true);
  return b.Build();
}

// What three training steps of every method leave, as one 64-bit digest per method.
inline std::map<std::string, uint64_t> StepDigests() {
  std::map<std::string, uint64_t> digests;
  for (nn::FineTuneMode mode : nn::AllFineTuneModes()) {
    std::vector<int32_t> predictions;
    const IntModel trained = TrainSteps(mode, 2, &predictions, WideSpec());
    uint64_t h = 0;
    auto add = [&h](int64_t v) { h = MixSeed(h, static_cast<uint64_t>(v)); };
    for (const Stage& st : trained.stages) {
      for (int64_t v : st.weight_master) add(v);
      for (int64_t v : st.multiplier) add(v);
      for (int64_t v : st.offset) add(v);
    }
    for (int32_t v : predictions) add(v);
    digests[std::string(nn::ToString(mode))] = h;
  }
  return digests;
}

}  // namespace nanotune::quant::testing
