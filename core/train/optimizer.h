#pragma once
// Optimizers with PyTorch semantics: Adam (torch.optim.Adam defaults: lr 1e-3,
// betas 0.9 / 0.999, eps 1e-8, no weight decay) and SGD with optional momentum.
// State is kept per parameter name, so a method change starts fresh moments.

#include <map>
#include <memory>
#include <string>
#include <vector>

#include "core/nn/network.h"

namespace nanotune::train {

struct AdamOptions {
  double lr = 1e-3;
  double beta1 = 0.9;
  double beta2 = 0.999;
  double eps = 1e-8;
  int threads = 1;  // each element's update is its own: the same bits with any count
};

struct SgdOptions {
  double lr = 1e-2;
  double momentum = 0.0;
};

class Optimizer {
 public:
  virtual ~Optimizer() = default;
  // Updates every parameter from its gradient.
  virtual void Step(const std::vector<nn::TrainedParameter>& parameters) = 0;
  // Bytes of optimizer state (moments) currently held.
  virtual int64_t state_bytes() const = 0;
  // Changes the learning rate from the next Step on (a schedule); the moments stay.
  virtual void set_lr(double lr) = 0;
};

class Adam : public Optimizer {
 public:
  explicit Adam(AdamOptions options = {}) : options_(options) {}
  void Step(const std::vector<nn::TrainedParameter>& parameters) override;
  int64_t state_bytes() const override;
  void set_lr(double lr) override { options_.lr = lr; }

  // Each parameter's moments and step count, by name: what a checkpoint keeps
  // (core/train/checkpoint.h) so that a resumed run takes the steps it would have.
  struct Moments {
    nn::Tensor m, v;
    int64_t step = 0;
  };
  const std::map<std::string, Moments>& moments() const { return state_; }
  void set_moments(std::map<std::string, Moments> moments) { state_ = std::move(moments); }

 private:
  AdamOptions options_;
  std::map<std::string, Moments> state_;
};

class Sgd : public Optimizer {
 public:
  explicit Sgd(SgdOptions options = {}) : options_(options) {}
  void Step(const std::vector<nn::TrainedParameter>& parameters) override;
  int64_t state_bytes() const override;
  void set_lr(double lr) override { options_.lr = lr; }

 private:
  SgdOptions options_;
  std::map<std::string, nn::Tensor> velocity_;
};

}  // namespace nanotune::train
