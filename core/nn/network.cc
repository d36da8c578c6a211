#include "core/nn/network.h"

#include <algorithm>
#include <cassert>
#include <stdexcept>

#include <Eigen/Core>

#include "core/nn/internal/batch_norm.h"
#include "core/nn/internal/conv2d.h"
#include "core/nn/internal/kernel_table.h"
#include "core/nn/internal/linear.h"
#include "core/nn/internal/network_impl.h"
#include "core/nn/internal/simple_layers.h"

namespace nanotune::nn {

std::unique_ptr<Layer> MakeLayer(const LayerSpec& spec, LayerParameters* params) {
  switch (spec.kind) {
    case LayerKind::kConv2d: return std::make_unique<Conv2d>(spec, params);
    case LayerKind::kBatchNorm2d: return std::make_unique<BatchNorm2d>(spec, params);
    case LayerKind::kReLU: return std::make_unique<ReLU>(spec);
    case LayerKind::kMaxPool2d: return std::make_unique<MaxPool2d>(spec);
    case LayerKind::kDropout: return std::make_unique<Dropout>(spec);
    case LayerKind::kFlatten: return std::make_unique<Flatten>(spec);
    case LayerKind::kLinear: return std::make_unique<Linear>(spec, params);
  }
  return nullptr;
}

NetworkImpl::NetworkImpl(Model model) : model_(std::move(model)) {
  CheckModelShapes(model_);
  // Eigen must not start threads of its own: parallelism (and the fixed order of
  // reductions that makes results independent of the thread count) is ours.
  Eigen::setNbThreads(1);
  // Chooses the kernels' CPU level now, so that a bad NANOTUNE_ISA throws here and
  // not inside a parallel loop.
  Kernels();
  const auto& specs = model_.spec.layers;
  for (size_t i = 0; i < specs.size(); ++i) {
    layers_.push_back(MakeLayer(specs[i], &model_.layers[i]));
  }
  for (size_t i = 0; i < specs.size(); ++i) {
    steps_.push_back({static_cast<int>(i), false});
    if (specs[i].kind == LayerKind::kBatchNorm2d && i + 1 < specs.size() &&
        specs[i + 1].kind == LayerKind::kReLU) {
      auto* bn = static_cast<BatchNorm2d*>(layers_[i].get());
      bn->set_fused_relu(true);
      ++i;  // the ReLU runs inside the BatchNorm
      if (i + 1 < specs.size() && bn->CanFuseMaxPool(specs[i + 1])) {
        bn->set_fused_max_pool(specs[i + 1]);
        ++i;  // and so does the max-pool
      }
    }
  }
  ConfigureTraining(config_);
}

void NetworkImpl::set_threads(int threads) {
  if (threads < 1) throw std::invalid_argument("threads must be >= 1, got " + std::to_string(threads));
  threads_ = threads;
}

void NetworkImpl::CheckInput(const Tensor& images) const {
  const FeatureShape in = model_.spec.input;
  const Shape s = images.shape();
  if (s.n < 1 || s.c != in.c || s.h != in.h || s.w != in.w) {
    throw std::invalid_argument("network input must be [N, " + std::to_string(in.c) + ", " +
                                std::to_string(in.h) + ", " + std::to_string(in.w) + "], got " +
                                s.ToString());
  }
}

LayerContext NetworkImpl::Context(bool training, uint64_t step) const {
  LayerContext ctx;
  ctx.threads = threads_;
  ctx.training = training;
  ctx.batch_norm = training ? config_.batch_norm : BatchNormMode::kRunningStatistics;
  ctx.dropout = training && config_.dropout;
  ctx.dropout_seed = config_.dropout_seed;
  ctx.step = step;
  return ctx;
}

Tensor NetworkImpl::Predict(const Tensor& images) {
  CheckInput(images);
  const BatchActivation& out = RunInference(images, steps_.size());
  const int outputs = static_cast<int>(out.shape().count());
  Tensor result(Shape{out.batch(), outputs, 1, 1});
  for (int n = 0; n < out.batch(); ++n) {
    for (int o = 0; o < outputs; ++o) result.at(n, o, 0, 0) = out.data()[int64_t{o} * out.batch() + n];
  }
  return result;
}

BatchActivation& NetworkImpl::RunInference(const Tensor& images, size_t end_step) {
  const LayerContext ctx = Context(false, 0);
  const auto& specs = model_.spec.layers;
  if (packed_.size() != specs.size()) {
    packed_.resize(specs.size());
    repack_.assign(specs.size(), true);
  }
  for (size_t i = 0; i < specs.size(); ++i) {
    if (repack_[i] && specs[i].kind == LayerKind::kConv2d) packed_[i].Pack(specs[i], model_.layers[i].weight.data());
    repack_[i] = false;
  }
  // Convolutions and max-pools run pixel-major on the direct kernels, every other
  // layer channel-major on its own Forward. A pixel-major output carries the zero
  // border its consumer (step t) needs; -1: the consumer wants channel-major.
  auto consumer_pad = [&](size_t t) {
    if (t >= end_step) return -1;
    const LayerSpec& consumer = specs[steps_[t].layer];
    if (consumer.kind == LayerKind::kConv2d) return consumer.padding;
    if (consumer.kind == LayerKind::kMaxPool2d) return 0;
    return -1;
  };
  predict_pixel_major_.resize(steps_.size() + 1);
  PixelMajorActivation& input = predict_pixel_major_.back();
  const PixelMajorActivation* pm = nullptr;  // the current activation: pixel-major, or
  BatchActivation* cm = nullptr;             // channel-major (one of predict_channel_major_)
  int next_cm = 0;                           // predict_channel_major_ slot to write next
  auto to_channel_major = [&]() {
    if (cm == nullptr) {
      ToChannelMajor(*pm, &predict_channel_major_[next_cm]);
      cm = &predict_channel_major_[next_cm];
      next_cm = 1 - next_cm;
      pm = nullptr;
    }
  };
  if (consumer_pad(0) >= 0) {
    ToPixelMajor(images, consumer_pad(0), &input);
    pm = &input;
  } else {
    ToChannelMajor(images, &predict_channel_major_[next_cm]);
    cm = &predict_channel_major_[next_cm];
    next_cm = 1 - next_cm;
  }
  for (size_t s = 0; s < end_step; ++s) {
    const int i = steps_[s].layer;
    const LayerSpec& spec = specs[i];
    PixelMajorActivation& pm_out = predict_pixel_major_[s];
    if (spec.kind == LayerKind::kConv2d) {
      // Fold a following running-statistics batch norm (and its fused ReLU) into the
      // conv, and a following 2x2 max-pool (which the batch norm may hold).
      ConvEpilogue epilogue;
      const LayerSpec* pool = nullptr;
      if (s + 1 < end_step && specs[steps_[s + 1].layer].kind == LayerKind::kBatchNorm2d) {
        auto* bn = static_cast<BatchNorm2d*>(layers_[steps_[s + 1].layer].get());
        bn->RunningAffine(&predict_scale_, &predict_shift_);
        epilogue = {predict_scale_.data(), predict_shift_.data(), bn->fused_relu()};
        pool = bn->fused_max_pool();
        ++s;
      }
      if (pool == nullptr && s + 1 < end_step && CanFuseMaxPool(specs[steps_[s + 1].layer])) {
        pool = &specs[steps_[s + 1].layer];
        ++s;
      }
      if (pm == nullptr || pm->pad() < spec.padding) {
        to_channel_major();
        ToPixelMajor(*cm, spec.padding, &input);
        pm = &input;
      }
      const float* bias = spec.has_bias ? model_.layers[i].bias.data() : nullptr;
      const int out_pad = consumer_pad(s + 1);
      if (out_pad >= 0 || pool != nullptr) {
        DirectConv(spec, packed_[i], bias, epilogue, *pm, std::max(0, out_pad), &pm_out, threads_, pool);
        pm = &pm_out;
      } else {
        DirectConv(spec, packed_[i], bias, epilogue, *pm, &predict_channel_major_[next_cm], threads_);
        cm = &predict_channel_major_[next_cm];
        next_cm = 1 - next_cm;
        pm = nullptr;
      }
    } else if (spec.kind == LayerKind::kMaxPool2d && pm != nullptr) {
      MaxPoolPixelMajor(spec, *pm, std::max(0, consumer_pad(s + 1)), &pm_out, threads_);
      pm = &pm_out;
    } else {
      to_channel_major();
      layers_[i]->Forward(*cm, &predict_channel_major_[next_cm], ctx);
      cm = &predict_channel_major_[next_cm];
      next_cm = 1 - next_cm;
    }
  }
  to_channel_major();
  return *cm;
}

void NetworkImpl::ConfigureTraining(const TrainingConfig& config) {
  config_ = config;
  const ModelSpec& spec = model_.spec;
  const int first_layer = nn::FirstTrainedLayer(config.mode, spec);
  first_backward_step_ = -1;
  for (size_t s = 0; s < steps_.size(); ++s) {
    const int i = steps_[s].layer;
    BackwardNeeds needs;
    if (first_layer >= 0 && i >= first_layer) {
      if (first_backward_step_ < 0) first_backward_step_ = static_cast<int>(s);
      needs.weight_grad = nn::Trains(config.mode, spec, i, nn::ParamRole::kWeight);
      needs.bias_grad = nn::Trains(config.mode, spec, i, nn::ParamRole::kBias);
      needs.input_grad = i > first_layer;
    }
    layers_[i]->set_backward_needs(needs);
    if (spec.layers[i].kind == LayerKind::kBatchNorm2d) {
      static_cast<BatchNorm2d*>(layers_[i].get())->set_training_mode(config.batch_norm);
    }
  }
  for (size_t s = 0; s < steps_.size(); ++s) {
    steps_[s].keep_output = s + 1 < steps_.size() && layers_[steps_[s + 1].layer]->backward_reads_input();
  }
  keep_input_ = layers_[steps_.front().layer]->backward_reads_input();
  // Steps in front of everything the method trains compute a fixed function when batch
  // norm uses running statistics: they run on the fused inference kernels. Dropout
  // ends the prefix (training applies it, inference does not).
  frozen_prefix_end_ = 0;
  if (config.batch_norm == BatchNormMode::kRunningStatistics) {
    const size_t limit = first_backward_step_ < 0 ? steps_.size() : static_cast<size_t>(first_backward_step_);
    while (frozen_prefix_end_ < limit && spec.layers[steps_[frozen_prefix_end_].layer].kind != LayerKind::kDropout) {
      ++frozen_prefix_end_;
    }
  }
  kept_.assign(steps_.size(), BatchActivation());
  input_ = BatchActivation();
  batch_ = 0;
}

Tensor NetworkImpl::TrainingForward(const Tensor& images, uint64_t step) {
  CheckInput(images);
  const LayerContext ctx = Context(true, step);
  batch_ = images.shape().n;
  const BatchActivation* x = &input_;
  if (frozen_prefix_end_ > 0) {
    BatchActivation& prefix = RunInference(images, frozen_prefix_end_);
    x = &prefix;
    if (steps_[frozen_prefix_end_ - 1].keep_output) {
      // Backward reads it after the inference buffers may have been reused: take it over.
      std::swap(kept_[frozen_prefix_end_ - 1], prefix);
      x = &kept_[frozen_prefix_end_ - 1];
    }
  } else {
    ToChannelMajor(images, &input_, threads_);
  }
  int scratch = 0;
  for (size_t s = frozen_prefix_end_; s < steps_.size(); ++s) {
    const bool by_sample = RunsBySample(s);
    const size_t out_step = by_sample ? s + 1 : s;  // whose output this writes
    BatchActivation* y = steps_[out_step].keep_output ? &kept_[out_step] : &scratch_[scratch];
    if (!steps_[out_step].keep_output) scratch = 1 - scratch;
    if (by_sample) {
      auto* conv = static_cast<Conv2d*>(layers_[steps_[s].layer].get());
      auto* bn = static_cast<BatchNorm2d*>(layers_[steps_[s + 1].layer].get());
      bn->BeginForwardBySample(x->batch(), y, ctx);
      conv->ForwardBySample(*x, ctx, [&](int n, const float* out, int64_t channel_stride) {
        bn->ForwardSample(n, out, channel_stride, y);
      });
    } else {
      layers_[steps_[s].layer]->Forward(*x, y, ctx);
    }
    x = y;
    s = out_step;
  }
  if (!keep_input_) input_ = BatchActivation();
  const int outputs = static_cast<int>(x->shape().count());
  Tensor result(Shape{batch_, outputs, 1, 1});
  for (int n = 0; n < batch_; ++n) {
    for (int o = 0; o < outputs; ++o) result.at(n, o, 0, 0) = x->data()[int64_t{o} * batch_ + n];
  }
  return result;
}

void NetworkImpl::Backward(const Tensor& output_grad) {
  if (batch_ == 0) throw std::logic_error("Network::Backward called before TrainingForward");
  const FeatureShape out_shape = model_.spec.output();
  const Shape g = output_grad.shape();
  if (g.n != batch_ || g.per_sample() != out_shape.count()) {
    throw std::invalid_argument("output gradient must be [" + std::to_string(batch_) + ", " +
                                std::to_string(out_shape.count()) + "], got " + g.ToString());
  }
  if (first_backward_step_ < 0) return;  // nothing is trained
  const LayerContext ctx = Context(true, 0);
  BatchActivation* dy = &grad_[0];
  dy->Resize(batch_, out_shape);
  for (int n = 0; n < batch_; ++n) {
    for (int o = 0; o < out_shape.c; ++o) dy->data()[int64_t{o} * batch_ + n] = output_grad.at(n, o, 0, 0);
  }
  static const BatchActivation kNone;
  auto input_of = [&](int s) -> const BatchActivation& {
    return s == 0 ? input_ : (steps_[s - 1].keep_output ? kept_[s - 1] : kNone);
  };
  for (int s = static_cast<int>(steps_.size()) - 1; s >= first_backward_step_; --s) {
    if (s - 1 >= first_backward_step_ && RunsBySample(s - 1)) {
      // The batch norm hands its input gradient to the conv in front sample by sample;
      // that conv has no input gradient to pass on.
      auto* conv = static_cast<Conv2d*>(layers_[steps_[s - 1].layer].get());
      auto* bn = static_cast<BatchNorm2d*>(layers_[steps_[s].layer].get());
      bn->BackwardBySample(*dy, ctx);
      conv->BackwardBySample(input_of(s - 1), batch_, [&](int n, float* out, int64_t channel_stride) {
        bn->InputGradientSample(n, out, channel_stride);
      }, ctx);
      break;
    }
    Layer& layer = *layers_[steps_[s].layer];
    const BatchActivation& x = input_of(s);
    BatchActivation* dx = layer.backward_needs().input_grad ? (dy == &grad_[0] ? &grad_[1] : &grad_[0])
                                                            : nullptr;
    layer.Backward(x, *dy, dx, ctx);
    if (dx == nullptr) break;
    dy = dx;
  }
}

std::vector<TrainedParameter> NetworkImpl::TrainedParameters() {
  std::vector<TrainedParameter> result;
  for (size_t i = 0; i < layers_.size(); ++i) {
    Layer& layer = *layers_[i];
    const std::string& name = model_.spec.layers[i].name;
    if (layer.backward_needs().weight_grad) {
      result.push_back({name + ".weight", &model_.layers[i].weight, &layer.weight_grad()});
      if (i < repack_.size()) repack_[i] = true;  // the caller may change them: Predict repacks
    }
    if (layer.backward_needs().bias_grad) {
      result.push_back({name + ".bias", &model_.layers[i].bias, &layer.bias_grad()});
    }
  }
  return result;
}

bool NetworkImpl::RunsBySample(size_t s) const {
  if (s + 1 >= steps_.size() || steps_[s].keep_output) return false;
  const LayerSpec& first = model_.spec.layers[steps_[s].layer];
  const LayerSpec& second = model_.spec.layers[steps_[s + 1].layer];
  return first.kind == LayerKind::kConv2d && second.kind == LayerKind::kBatchNorm2d &&
         static_cast<const Conv2d&>(*layers_[steps_[s].layer]).RunsBySample() &&
         static_cast<const BatchNorm2d&>(*layers_[steps_[s + 1].layer]).TakesSamples(config_.batch_norm);
}

double NetworkImpl::KeptBytesPerFrame() const {
  if (batch_ == 0) return 0.0;
  int64_t bytes = input_.bytes();
  for (const auto& kept : kept_) bytes += kept.bytes();
  for (const auto& step : steps_) bytes += layers_[step.layer]->kept_bytes();
  return static_cast<double>(bytes) / batch_;
}

Network::Network(Model model) : impl_(std::make_unique<NetworkImpl>(std::move(model))) {}
Network::~Network() = default;
Network::Network(Network&&) noexcept = default;
Network& Network::operator=(Network&&) noexcept = default;

const Model& Network::model() const { return impl_->model(); }
const ModelSpec& Network::spec() const { return impl_->spec(); }
void Network::set_threads(int threads) { impl_->set_threads(threads); }
int Network::threads() const { return impl_->threads(); }
Tensor Network::Predict(const Tensor& images) { return impl_->Predict(images); }
void Network::ConfigureTraining(const TrainingConfig& config) { impl_->ConfigureTraining(config); }
const TrainingConfig& Network::training_config() const { return impl_->training_config(); }
Tensor Network::TrainingForward(const Tensor& images, uint64_t step) {
  return impl_->TrainingForward(images, step);
}
void Network::Backward(const Tensor& output_grad) { impl_->Backward(output_grad); }
std::vector<TrainedParameter> Network::TrainedParameters() { return impl_->TrainedParameters(); }
double Network::KeptBytesPerFrame() const { return impl_->KeptBytesPerFrame(); }

void ObserveLayerOutputs(const Model& model, const Tensor& images, int threads,
                         const std::function<void(int layer, std::span<const float> output)>& observe) {
  Model copy = model;  // layers bind to their parameters
  CheckModelShapes(copy);
  LayerContext context;
  context.threads = threads;
  BatchActivation a, b;
  ToChannelMajor(images, &a);
  for (size_t i = 0; i < copy.spec.layers.size(); ++i) {
    const std::unique_ptr<Layer> layer = MakeLayer(copy.spec.layers[i], &copy.layers[i]);
    layer->Forward(a, &b, context);
    observe(static_cast<int>(i), std::span<const float>(b.data(), static_cast<size_t>(b.size())));
    std::swap(a, b);
  }
}

}  // namespace nanotune::nn
