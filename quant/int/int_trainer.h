#pragma once
// The integer training step of the GAP8 path for every fine-tuning method: a
// training forward that keeps what the method's backward reads, the backward pass
// (stopping at nn::FirstTrainedLayer), parameter gradients in fixed point and the
// optimizer update of the int32 master copies. Which parameters train comes from
// nn::Trains on the float ModelSpec the integer model was quantized from.

#include <cstdint>
#include <span>
#include <vector>

#include "core/nn/finetune_mode.h"
#include "core/nn/model_spec.h"
#include "quant/int/int_model.h"
#include "quant/int/optimizer.h"

namespace nanotune::quant {

// Runs inference: images n x input_count uint8 -> n x outputs Q16 poses.
std::vector<int32_t> PredictQ16(const IntModel& model, std::span<const uint8_t> images, int n, int threads);

enum class TensorRole { kWeight, kMultiplier, kOffset };

// One trained int32 master tensor and its gradient from the last Backward.
struct TrainedTensor {
  int stage = 0;
  TensorRole role = TensorRole::kWeight;
  int64_t rows = 0;  // output channels: learning rates are per row
  std::vector<int64_t> gradient;
  int gradient_exp = 0;
};

struct IntTrainingConfig {
  nn::FineTuneMode mode = nn::FineTuneMode::kAll;
  bool dropout = true;
  uint64_t dropout_seed = 0;
  int threads = 1;
};

class IntTrainer {
 public:
  // `model` is trained in place and must outlive the trainer; `spec` is the float
  // description it was quantized from (for the method rules). Throws
  // std::invalid_argument when a stage names a layer the spec does not have.
  IntTrainer(IntModel* model, const nn::ModelSpec& spec, const IntTrainingConfig& config);

  // Training forward of n images at training step `step` -> n x outputs Q16 poses.
  std::span<const int32_t> Forward(std::span<const uint8_t> images, int n, uint64_t step);
  // dL/dpredictions (n x outputs, value * 2^exponent per Q16 unit... i.e. per pose unit
  // of 2^-16) of the last Forward -> the gradients of trained().
  void Backward(std::span<const int64_t> output_grad, int exponent);
  // Updates the master copies (and the int8 weights) from the last gradients.
  // `rates[k]` belongs to trained()[k].
  void AdamStep(std::span<const LearningRates> rates);
  void SgdStep(int lr_exp);

  const std::vector<TrainedTensor>& trained() const { return trained_; }
  std::span<int32_t> Master(const TrainedTensor& tensor);
  int first_stage() const { return first_stage_; }
  // Bytes the backward reads from the forward, per frame (the plan; see docs/quant.md).
  int64_t KeptBytesPerFrame() const { return kept_bytes_per_frame_; }
  int64_t OptimizerStateBytes() const;

 private:
  struct StagePlan {
    bool weight = false, multiplier = false, offset = false;
    bool input_grad = false;  // the error continues to the stage in front
    // The backward masks the error with relu_pass_ (a conv the backward crosses, or a
    // max pool behind one), not with the stored output (kernels.h, RequantizeConv).
    bool relu_pass = false;
  };
  void PrepareStage(int s, int n, bool training);
  void ForwardStageSample(int s, int i, uint64_t step, uint8_t* col, int32_t* acc);
  // `error` is dL/d(stage output), or with `pool` >= 0 the error of that tiling max
  // pool behind the stage; on return, the error at the stage's input. It runs the steps
  // below in order (docs/quant.md, "Backward"):
  void BackwardParameterStage(int s, int n, int pool, std::vector<int64_t>* error, int* error_exp);
  struct StageError;  // E = Norm16(error) and its per-channel sums (int_trainer.cc)
  StageError RoundStageError(int s, int n, int pool, const std::vector<int64_t>& error, int error_exp);
  void BatchNormGradients(int s, int n, const StageError& e);  // offsets' and multipliers'
  void MultiplierGradient(int s, int n, const StageError& e, TrainedTensor* t);
  const int16_t* AccumulatorError(int s, int n, const StageError& e, int* d_exp);  // D, dL/dacc
  void WeightAndInputGradients(int s, int n, const int16_t* d16, int d_exp, std::vector<int64_t>* error,
                               int* error_exp);
  const uint8_t* StageInput(int s) const;
  // Where the error passes at stage s's output: relu_pass_[s], or the output itself.
  const uint8_t* ReluMask(int s) const;

  IntModel* model_;
  IntTrainingConfig config_;
  std::vector<StagePlan> plan_;
  int first_stage_ = -1;
  int64_t kept_bytes_per_frame_ = 0;
  std::vector<TrainedTensor> trained_;
  std::vector<FixedPointAdam> adam_;

  int batch_ = 0;
  uint64_t step_ = 0;
  std::vector<uint8_t> images_;  // a copy of the last Forward's input
  std::vector<std::vector<uint8_t>> outputs_;   // per stage, uint8 activations (not the linear)
  std::vector<std::vector<uint8_t>> argmax_;    // per max-pool stage
  std::vector<std::vector<uint8_t>> relu_pass_; // per stage with plan_[s].relu_pass
  std::vector<int> output_exp_;                 // actual exponent of each stage's output
  std::vector<int32_t> predictions_;
  // The backward's int16 error and dL/dacc of the stage at hand, kept across stages and
  // steps: resized, never cleared, so a step does not zero and fault in fresh pages.
  std::vector<int16_t> e16_, d16_, unpooled16_;
  // The int64 error at the stage at hand and the buffer its input gradient is written
  // to, swapped at each stage; they only grow (their sizes are not the error's).
  std::vector<int64_t> error_, spare_error_;
  // MaskedMaxAbs of the error at stage input_error_max_of_'s output (masked by that
  // output), formed by the input gradient that wrote it; -1: none.
  uint64_t input_error_max_ = 0;
  int input_error_max_of_ = -1;
};

}  // namespace nanotune::quant
