#pragma once
// A supervised objective over seeded random frames and labels, for tests that
// exercise the training machinery rather than learning anything.

#include <random>
#include <vector>

#include "core/train/pose_loss.h"
#include "core/train/trainer.h"

namespace nanotune::train {

class RandomObjective : public Objective {
 public:
  RandomObjective(int64_t frames, uint64_t seed, int height = 96, int width = 160)
      : frames_(frames), height_(height), width_(width) {
    std::mt19937_64 rng(seed);
    pixels_.resize(frames * height * width);
    for (auto& p : pixels_) p = static_cast<float>(rng() % 256);
    for (int64_t i = 0; i < frames; ++i) {
      labels_.push_back({1.0 + (rng() % 1000) * 1e-3, (rng() % 1000) * 1e-3 - 0.5,
                         (rng() % 1000) * 2e-4 - 0.1, (rng() % 1000) * 6e-3 - 3.0});
    }
  }
  int64_t items() const override { return frames_; }
  void MakeBatch(std::span<const int64_t> items, uint64_t, nn::Tensor* images) override {
    images->Resize(nn::Shape{static_cast<int>(items.size()), 1, height_, width_});
    targets_.clear();
    const int64_t per = int64_t{height_} * width_;
    for (size_t k = 0; k < items.size(); ++k) {
      std::copy(pixels_.begin() + items[k] * per, pixels_.begin() + (items[k] + 1) * per, images->sample(k));
      targets_.push_back(labels_[items[k]]);
    }
  }
  double Loss(const nn::Tensor& predictions, nn::Tensor* grad) override {
    return PoseL1Loss(predictions, targets_, grad);
  }

 private:
  int64_t frames_;
  int height_, width_;
  std::vector<float> pixels_;
  std::vector<geometry::Pose4d> labels_;
  std::vector<geometry::Pose4d> targets_;
};

}  // namespace nanotune::train
