#include "quant/int/int_trainer.h"

#include <omp.h>

#include <algorithm>
#include <bit>
#include <memory>
#include <set>
#include <stdexcept>
#include <string>

#include "quant/int/fixed_point.h"
#include "quant/int/kernels.h"

namespace nanotune::quant {
namespace {

// Scratch of ForwardAccumulate for one sample of the largest conv stage.
int64_t ColBytes(const IntModel& model) {
  int64_t bytes = 1;
  for (const Stage& s : model.stages) {
    if (s.kind == StageKind::kConv) bytes = std::max(bytes, VnniScratchBytes(s));
  }
  return bytes;
}

int64_t AccCount(const IntModel& model) {
  int64_t count = 1;
  for (const Stage& s : model.stages) count = std::max(count, s.out_count());
  return count;
}

// The first `count` elements of `buffer`, which only grows: its contents are
// overwritten, so a step neither zeroes nor faults in fresh pages.
int64_t* GrowTo(std::vector<int64_t>* buffer, int64_t count) {
  if (static_cast<int64_t>(buffer->size()) < count) buffer->resize(count);
  return buffer->data();
}

// Forward of one parameter stage on one sample (relu_pass: RequantizeConv's, or null).
void ParameterStageSample(const Stage& s, const uint8_t* x, int in_exp, uint8_t* col, int32_t* acc, uint8_t* y8,
                          int32_t* y32, uint8_t* relu_pass = nullptr) {
  if (s.kind == StageKind::kConv) return ForwardConv(s, x, in_exp, col, acc, y8, relu_pass);
  ForwardAccumulate(s, x, col, acc);
  RequantizeLinear(s, acc, in_exp, y32);
}

// A max pool's relu_pass from the conv's in front (`pass_in`) for one sample: the
// window maximum, nonzero where the pool's error reaches a positive conv output. Where
// the pool's output y is 0 but a value in the window was positive (and rounded to 0),
// the error goes to the first such value: argmax moves there (it is read by the
// backward only; y, the forward's, does not change).
void PoolReluPass(const Stage& pool, const uint8_t* pass_in, const uint8_t* y, uint8_t* pass, uint8_t* argmax) {
  MaxPoolForward(pool, pass_in, pass, nullptr);
  const int64_t plane = int64_t{pool.out_h} * pool.out_w;
  for (int c = 0; c < pool.out_c; ++c) {
    // Which outputs these are is data: a branch per output mispredicted on half of
    // them. A branch-free pass (vectorised) finds the runs of 64 outputs that have any,
    // a second marks them in a word, and the loop visits the marks.
    for (int64_t base = c * plane; base < (c + 1) * plane; base += 64) {
      const int64_t end = std::min(base + 64, (c + 1) * plane);
      uint8_t any = 0;
      for (int64_t o = base; o < end; ++o) any |= static_cast<uint8_t>((y[o] == 0) & (pass[o] != 0));
      if (any == 0) continue;
      uint64_t marks = 0;
      for (int64_t o = base; o < end; ++o) marks |= static_cast<uint64_t>((y[o] == 0) & (pass[o] != 0)) << (o - base);
      for (; marks != 0; marks &= marks - 1) {
        const int64_t o = base + std::countr_zero(marks), at = o - c * plane;
        const int oy = static_cast<int>(at / pool.out_w), ox = static_cast<int>(at % pool.out_w);
        const uint8_t* window = pass_in + (int64_t{c} * pool.in_h + oy * pool.stride) * pool.in_w + ox * pool.stride;
        int first = 0;
        while (window[(first / pool.kernel) * pool.in_w + first % pool.kernel] == 0) ++first;
        argmax[o] = static_cast<uint8_t>(first);
      }
    }
  }
}

// sum E (mask - y) over a row: RoundErrorRow's sum of E y read from the mask, less this,
// is the sum of E y. They differ only where y is 0 and the mask 1 (a positive value
// rounded to 0).
int64_t ErrorTimesMaskExcess(const int16_t* e16, const uint8_t* mask, const uint8_t* y, int64_t length) {
  int64_t sum = 0;
  for (int64_t p = 0; p < length; ++p) sum += int64_t{e16[p]} * (mask[p] - y[p]);
  return sum;
}

// D of `count` samples side by side per channel ([out_c][count x pixels]) in `rows`, so
// that the weight and input gradients see rows long enough to vectorise; one sample's
// D, already [out_c][pixels], as it is.
const int16_t* GroupErrorRows(const Stage& st, const int16_t* d, int count, int16_t* rows) {
  if (count == 1) return d;
  const int pixels = st.out_pixels();
  const int64_t out_count = st.out_count(), length = int64_t{count} * pixels;
  for (int c = 0; c < st.out_c; ++c) {
    for (int j = 0; j < count; ++j) {
      const int16_t* from = d + j * out_count + int64_t{c} * pixels;
      std::copy(from, from + pixels, rows + c * length + int64_t{j} * pixels);
    }
  }
  return rows;
}

// The weight gradient's other factor for `count` samples from x: [taps][count x pixels]
// in `rows` (a conv's Im2Col through `col`, a linear stage's inputs, one "pixel" per
// sample); one sample's Im2Col in `col` (or a linear stage's input as it is).
const uint8_t* GroupInputRows(const Stage& st, const uint8_t* x, int count, uint8_t* col, uint8_t* rows) {
  const bool conv = st.kind == StageKind::kConv;
  const int64_t in_count = st.in_count();
  if (count == 1) {
    if (!conv) return x;
    Im2Col(st, x, col);
    return col;
  }
  const int pixels = st.out_pixels(), taps = st.taps();
  const int64_t length = int64_t{count} * pixels;
  for (int j = 0; j < count; ++j) {
    const uint8_t* xj = x + j * in_count;
    if (conv) {
      Im2Col(st, xj, col);
      for (int t = 0; t < taps; ++t) {
        std::copy_n(col + int64_t{t} * pixels, pixels, rows + t * length + int64_t{j} * pixels);
      }
    } else {
      for (int t = 0; t < taps; ++t) rows[t * length + j] = xj[t];
    }
  }
  return rows;
}

}  // namespace

std::vector<int32_t> PredictQ16(const IntModel& model, std::span<const uint8_t> images, int n, int threads) {
  if (static_cast<int64_t>(images.size()) != n * model.input_count()) {
    throw std::invalid_argument("PredictQ16: " + std::to_string(images.size()) + " bytes are not " +
                                std::to_string(n) + " images of " + std::to_string(model.input_count()));
  }
  const int outputs = model.outputs();
  std::vector<int32_t> predictions(static_cast<size_t>(n) * outputs);
  int64_t largest = model.input_count();
  for (const Stage& s : model.stages) largest = std::max(largest, s.out_count());
  const int64_t col_bytes = ColBytes(model), acc_count = AccCount(model);
#pragma omp parallel num_threads(threads)
  {
    std::vector<uint8_t> a(largest), b(largest), col(col_bytes);
    std::vector<int32_t> acc(acc_count);
#pragma omp for schedule(static)
    for (int i = 0; i < n; ++i) {
      std::copy_n(images.data() + i * model.input_count(), model.input_count(), a.data());
      for (const Stage& s : model.stages) {
        switch (s.kind) {
          case StageKind::kConv:
          case StageKind::kLinear:
            ParameterStageSample(s, a.data(), s.in_exp, col.data(), acc.data(), b.data(),
                                 predictions.data() + int64_t{i} * outputs);
            break;
          case StageKind::kMaxPool: MaxPoolForward(s, a.data(), b.data(), nullptr); break;
          case StageKind::kDropout: std::copy_n(a.data(), s.in_count(), b.data()); break;
        }
        std::swap(a, b);
      }
    }
  }
  return predictions;
}

IntTrainer::IntTrainer(IntModel* model, const nn::ModelSpec& spec, const IntTrainingConfig& config)
    : model_(model), config_(config) {
  CheckIntModel(*model);
  const int layers = static_cast<int>(spec.layers.size());
  auto check = [&](int layer) {
    if (layer >= layers) {
      throw std::invalid_argument("integer model '" + model->name + "' names layer " + std::to_string(layer) +
                                  " but the model description has " + std::to_string(layers));
    }
    return layer;
  };
  auto trains = [&](int layer, nn::ParamRole role) {
    return layer >= 0 && nn::Trains(config.mode, spec, check(layer), role);
  };
  const int first_layer = nn::FirstTrainedLayer(config.mode, spec);
  const int stages = static_cast<int>(model->stages.size());
  plan_.resize(stages);
  for (int s = 0; s < stages; ++s) {
    const Stage& st = model->stages[s];
    for (int layer : {st.spec_layer, st.bn_layer, st.relu_layer}) {
      if (layer >= 0 && layer == first_layer && first_stage_ < 0) first_stage_ = s;
    }
    if (!st.has_parameters()) continue;
    plan_[s].weight = trains(st.spec_layer, nn::ParamRole::kWeight);
    plan_[s].multiplier = trains(st.bn_layer, nn::ParamRole::kWeight);
    plan_[s].offset = trains(st.bn_layer, nn::ParamRole::kBias) || trains(st.spec_layer, nn::ParamRole::kBias);
  }
  // What the backward reads: inputs of stages whose weights train, outputs of conv
  // stages it crosses (ReLU mask, multiplier gradient), argmax of pools it crosses.
  std::set<int> kept_outputs;  // -1 = the input images
  for (int s = std::max(first_stage_, 0); first_stage_ >= 0 && s < stages; ++s) {
    const Stage& st = model->stages[s];
    plan_[s].input_grad = s > first_stage_;
    plan_[s].relu_pass = st.kind == StageKind::kConv ||
                         (st.kind == StageKind::kMaxPool && s > first_stage_ && plan_[s - 1].relu_pass);
    if (plan_[s].weight) kept_outputs.insert(s - 1);
    // A conv's output and one bit per output: positive before rounding (relu_pass).
    if (st.kind == StageKind::kConv) kept_outputs.insert(s);
    if (st.kind == StageKind::kConv) kept_bytes_per_frame_ += (st.out_count() + 7) / 8;
    if (st.kind == StageKind::kMaxPool && plan_[s].input_grad) kept_bytes_per_frame_ += st.out_count();
  }
  for (int k : kept_outputs) {
    kept_bytes_per_frame_ += k < 0 ? model->input_count() : model->stages[k].out_count();
  }
  for (int s = 0; s < stages; ++s) {
    const Stage& st = model->stages[s];
    auto add = [&](TensorRole role, bool on) {
      if (on) trained_.push_back({s, role, st.out_c, {}, 0});
    };
    add(TensorRole::kWeight, plan_[s].weight);
    add(TensorRole::kMultiplier, plan_[s].multiplier);
    add(TensorRole::kOffset, plan_[s].offset);
  }
  adam_.resize(trained_.size());
  outputs_.resize(stages);
  argmax_.resize(stages);
  relu_pass_.resize(stages);
  output_exp_.resize(stages);
}

std::span<int32_t> IntTrainer::Master(const TrainedTensor& t) {
  Stage& st = model_->stages[t.stage];
  switch (t.role) {
    case TensorRole::kWeight: return st.weight_master;
    case TensorRole::kMultiplier: return st.multiplier;
    case TensorRole::kOffset: return st.offset;
  }
  return {};
}

int64_t IntTrainer::OptimizerStateBytes() const {
  int64_t bytes = 0;
  for (const FixedPointAdam& a : adam_) bytes += a.state_bytes();
  return bytes;
}

const uint8_t* IntTrainer::StageInput(int s) const {
  return s == 0 ? images_.data() : outputs_[s - 1].data();
}

const uint8_t* IntTrainer::ReluMask(int s) const {
  return plan_[s].relu_pass ? relu_pass_[s].data() : outputs_[s].data();
}

void IntTrainer::PrepareStage(int s, int n, bool training) {
  const Stage& st = model_->stages[s];
  const int in_exp = s == 0 ? st.in_exp : output_exp_[s - 1];
  const bool dropping = st.kind == StageKind::kDropout && training && config_.dropout && st.dropout_drop_q31 > 0;
  // Kept values are scaled by 1 / (1 - p): the power-of-two part goes to the exponent.
  output_exp_[s] = dropping ? in_exp + DropoutScaleOf(st.dropout_drop_q31).exp_gain : st.out_exp;
  if (st.kind != StageKind::kLinear) outputs_[s].resize(n * st.out_count());
  if (st.kind == StageKind::kMaxPool) argmax_[s].resize(n * st.out_count());
  if (training && plan_[s].relu_pass) relu_pass_[s].resize(n * st.out_count());
  if (st.kind == StageKind::kLinear) predictions_.resize(static_cast<size_t>(n) * st.out_c);
}

void IntTrainer::ForwardStageSample(int s, int i, uint64_t step, uint8_t* col, int32_t* acc) {
  const Stage& st = model_->stages[s];
  const int64_t in_count = st.in_count(), out_count = st.out_count();
  const uint8_t* xi = StageInput(s) + i * in_count;
  switch (st.kind) {
    case StageKind::kDropout: {
      const bool active = output_exp_[s] != (s == 0 ? st.in_exp : output_exp_[s - 1]);
      uint8_t* y = outputs_[s].data() + i * out_count;
      if (!active) {
        std::copy_n(xi, in_count, y);
        break;
      }
      const DropoutScale scale = DropoutScaleOf(st.dropout_drop_q31);
      std::vector<uint8_t> keep(in_count);
      DropoutKeepMask(st.dropout_drop_q31, config_.dropout_seed, step, i, in_count, keep.data());
      for (int64_t f = 0; f < in_count; ++f) {
        // multiplier 2^-shift <= 1, so the scaled value stays in 0..255.
        y[f] = keep[f] != 0 ? static_cast<uint8_t>(RoundShift<int32_t>(int32_t{xi[f]} * scale.multiplier, scale.shift))
                            : uint8_t{0};
      }
      break;
    }
    case StageKind::kMaxPool:
      MaxPoolForward(st, xi, outputs_[s].data() + i * out_count, argmax_[s].data() + i * out_count);
      if (plan_[s].relu_pass) {
        PoolReluPass(st, relu_pass_[s - 1].data() + i * in_count, outputs_[s].data() + i * out_count,
                     relu_pass_[s].data() + i * out_count, argmax_[s].data() + i * out_count);
      }
      break;
    case StageKind::kConv:
    case StageKind::kLinear:
      ParameterStageSample(st, xi, s == 0 ? st.in_exp : output_exp_[s - 1], col, acc,
                           st.kind == StageKind::kConv ? outputs_[s].data() + i * out_count : nullptr,
                           predictions_.data() + int64_t{i} * st.out_c,
                           plan_[s].relu_pass ? relu_pass_[s].data() + i * out_count : nullptr);
      break;
  }
}

std::span<const int32_t> IntTrainer::Forward(std::span<const uint8_t> images, int n, uint64_t step) {
  if (static_cast<int64_t>(images.size()) != n * model_->input_count()) {
    throw std::invalid_argument("IntTrainer::Forward: " + std::to_string(images.size()) + " bytes are not " +
                                std::to_string(n) + " images");
  }
  images_.assign(images.begin(), images.end());  // kept: the first stage's weight gradient reads it
  batch_ = n;
  step_ = step;
  const int stages = static_cast<int>(model_->stages.size());
  for (int s = 0; s < stages; ++s) PrepareStage(s, n, true);
  // One parallel region per batch: each sample runs through every stage.
  const int64_t col_bytes = ColBytes(*model_), acc_count = AccCount(*model_);
#pragma omp parallel num_threads(config_.threads)
  {
    std::vector<uint8_t> col(col_bytes);
    std::vector<int32_t> acc(acc_count);
#pragma omp for schedule(static)
    for (int i = 0; i < n; ++i) {
      for (int s = 0; s < stages; ++s) ForwardStageSample(s, i, step, col.data(), acc.data());
    }
  }
  return predictions_;
}

// The error at one parameter stage's output as the stage's gradients read it: its
// layout (at a tiling max pool's resolution when the pool behind the stage hands its
// error on, BackwardParameterStage), E = Norm16 of it and the per-channel sums of E.
struct IntTrainer::StageError {
  int pool = -1;                 // the max pool whose error this is, or -1: the stage's own
  int row_pixels = 0;            // one row: a channel of one sample
  int64_t row_count = 0;         // per sample: out_c rows
  int64_t rows = 0;              // n x out_c; row r is sample r / out_c, channel r % out_c
  const uint8_t* relu = nullptr; // where the error passes, at its resolution (nullptr: linear)
  const uint8_t* outputs = nullptr;  // the uint8 outputs there (nullptr: linear)
  int in_exp = 0;                // exponent of the stage's input
  const int16_t* e16 = nullptr;  // E, n x row_count
  int e_exp = 0;                 // exponent of E
  std::vector<ErrorRowSums> channel_sums;  // per channel, over the batch
};

// E = Norm16(the error, zero where a conv's ReLU output is 0): the largest |value| over
// rows (a channel of a sample each) in parallel, then per channel, one thread's each, E
// and the sums the batch-norm gradients need, in one pass. Integer sums are exact, so
// the bits do not depend on the thread count.
IntTrainer::StageError IntTrainer::RoundStageError(int s, int n, int pool, const std::vector<int64_t>& error,
                                                   int error_exp) {
  const Stage& st = model_->stages[s];
  const bool pooled = pool >= 0;
  StageError e;
  e.pool = pool;
  e.row_pixels = pooled ? model_->stages[pool].out_pixels() : st.out_pixels();
  e.row_count = int64_t{st.out_c} * e.row_pixels;
  e.rows = int64_t{n} * st.out_c;
  if (st.kind == StageKind::kConv) {
    e.relu = ReluMask(pooled ? pool : s);
    e.outputs = (pooled ? outputs_[pool] : outputs_[s]).data();
  }
  e.in_exp = s == 0 ? st.in_exp : output_exp_[s - 1];
  const int threads = config_.threads;
  const int64_t row_pixels = e.row_pixels, row_count = e.row_count, rows = e.rows;
  const int64_t* error_in = error.data();
  const uint8_t* relu = e.relu;
  const bool mask_is_output = relu == e.outputs;
  // The error's masked norm: formed by the stage behind as it wrote the error when it
  // could (the error of this stage's output, or of the pool behind it: same mask).
  const int error_of = pooled ? pool : s;
  uint64_t error_max = input_error_max_;
  if (input_error_max_of_ != error_of) {
    error_max = 0;
#pragma omp parallel for num_threads(threads) schedule(static) reduction(max : error_max)
    for (int64_t r = 0; r < rows; ++r) {
      const int64_t base = r * row_pixels;
      error_max =
          std::max(error_max, MaskedMaxAbs(error_in + base, relu == nullptr ? nullptr : relu + base, row_pixels));
    }
  }
  input_error_max_of_ = -1;
  const int e_shift = ShiftToFit(error_max, 15);
  e16_.resize(n * row_count);
  int16_t* e16 = e16_.data();
  e.channel_sums.resize(st.out_c);
#pragma omp parallel for num_threads(threads) schedule(static)
  for (int c = 0; c < st.out_c; ++c) {
    ErrorRowSums total;
    for (int i = 0; i < n; ++i) {
      const int64_t base = i * row_count + int64_t{c} * row_pixels;
      const ErrorRowSums row =
          RoundErrorRow(error_in + base, relu == nullptr ? nullptr : relu + base, row_pixels, e_shift, e16 + base);
      total.e += row.e;
      total.ey += row.ey;
      if (!mask_is_output) total.ey -= ErrorTimesMaskExcess(e16 + base, relu + base, e.outputs + base, row_pixels);
      total.max_abs = std::max(total.max_abs, row.max_abs);
    }
    e.channel_sums[c] = total;
  }
  e.e16 = e16;
  e.e_exp = error_exp + e_shift;
  return e;
}

// The offset and multiplier gradients of stage s, where they train, from E.
void IntTrainer::BatchNormGradients(int s, int n, const StageError& e) {
  const Stage& st = model_->stages[s];
  for (TrainedTensor& t : trained_) {
    if (t.stage != s) continue;
    if (t.role == TensorRole::kOffset) {
      t.gradient.assign(st.out_c, 0);
      for (int c = 0; c < st.out_c; ++c) t.gradient[c] = e.channel_sums[c].e;
      t.gradient_exp = e.e_exp + st.offset_exp;
    } else if (t.role == TensorRole::kMultiplier) {
      MultiplierGradient(s, n, e, &t);
    }
  }
}

// dL/dm_c = sum E (y 2^(e_y - e_b) - b_c) / m_c (docs/quant.md). When e_y >= e_b the
// shift is exact, so the sum is 2^(e_y - e_b) sum E y - b_c sum E: two int64 sums
// (|E y| < 2^23) in place of an int128 product per element, the same value.
void IntTrainer::MultiplierGradient(int s, int n, const StageError& e, TrainedTensor* t) {
  const Stage& st = model_->stages[s];
  std::vector<int128> sums(st.out_c, 0);
  const uint8_t* outputs = e.outputs;
  const int y_shift = st.out_exp - st.offset_exp;
#pragma omp parallel for num_threads(config_.threads) schedule(static)
  for (int c = 0; c < st.out_c; ++c) {
    if (y_shift >= 0) {
      sums[c] = (int128{e.channel_sums[c].ey} << y_shift) - int128{st.offset[c]} * e.channel_sums[c].e;
      continue;
    }
    int128 sum = 0;
    for (int i = 0; i < n; ++i) {
      const int64_t base = i * e.row_count + int64_t{c} * e.row_pixels;
      for (int p = 0; p < e.row_pixels; ++p) {
        const int64_t a = RoundShift<int64_t>(outputs[base + p], -y_shift) - st.offset[c];
        sum += int128{e.e16[base + p]} * a;
      }
    }
    sums[c] = sum;
  }
  int bits = 0;
  for (int128 v : sums) bits = std::max(bits, BitLength(static_cast<uint128>(v < 0 ? -v : v)));
  const int shift = std::max(0, bits - 40);
  t->gradient.assign(st.out_c, 0);
  for (int c = 0; c < st.out_c; ++c) {
    const int128 numerator = RoundShift<int128>(sums[c], shift) << 20;
    t->gradient[c] = st.multiplier[c] == 0 ? 0 : static_cast<int64_t>(DivRound(numerator, st.multiplier[c]));
  }
  t->gradient_exp = e.e_exp + st.offset_exp + shift - 20;
}

// D = Norm16(E m_c), dL/dacc at the stage's own resolution (spread to the pool's
// windows when E is the pool's); returns D and sets *d_exp to its exponent.
const int16_t* IntTrainer::AccumulatorError(int s, int n, const StageError& e, int* d_exp) {
  const Stage& st = model_->stages[s];
  const int threads = config_.threads;
  // Formed per channel without the int64 product tensor: the largest |E m_c| is the
  // largest over channels of |m_c| times the channel's largest |E|, so the shift is
  // Norm16's own.
  uint64_t max_abs = 0;
  for (int c = 0; c < st.out_c; ++c) max_abs = std::max(max_abs, e.channel_sums[c].max_abs * AbsU(st.multiplier[c]));
  const int d_shift = ShiftToFit(max_abs, 15);
  d16_.resize(n * e.row_count);
  int16_t* d16 = d16_.data();
#pragma omp parallel for num_threads(threads) schedule(static)
  for (int64_t r = 0; r < e.rows; ++r) {
    const int64_t base = r * e.row_pixels;
    ScaleErrorRow(e.e16 + base, st.multiplier[r % st.out_c], d_shift, e.row_pixels, d16 + base);
  }
  if (e.pool >= 0) {  // D to the stage's resolution: each window's value at its argmax
    const Stage& pool_stage = model_->stages[e.pool];
    const int64_t out_count = st.out_count();
    unpooled16_.resize(n * out_count);
#pragma omp parallel for num_threads(threads) schedule(static)
    for (int i = 0; i < n; ++i) {
      MaxPoolUnpool(pool_stage, d16 + i * e.row_count, argmax_[e.pool].data() + i * e.row_count,
                    unpooled16_.data() + i * out_count);
    }
    d16 = unpooled16_.data();
  }
  *d_exp = e.e_exp + e.in_exp - st.scale_shift + d_shift;
  return d16;
}

// dL/dW = sum D x and dL/dx = W^T D of stage s from D at exponent d_exp; the input
// gradient replaces *error (exponent *error_exp) when the error goes on.
void IntTrainer::WeightAndInputGradients(int s, int n, const int16_t* d16, int d_exp, std::vector<int64_t>* error,
                                         int* error_exp) {
  const Stage& st = model_->stages[s];
  const StagePlan& plan = plan_[s];
  const int threads = config_.threads;
  const int pixels = st.out_pixels();
  const int64_t out_count = st.out_count(), in_count = st.in_count();
  const int in_exp = s == 0 ? st.in_exp : output_exp_[s - 1];
  const uint8_t* x = StageInput(s);
  // Samples go in groups whose rows (pixels x samples) are at least kGroupRow long, so
  // that stages with small outputs (3x5 pixels at the end of Frontnet) still vectorise;
  // one group per thread at a time. The sums are exact, so grouping and thread count
  // do not change a bit.
  constexpr int kGroupRow = 256;
  const int group = std::min(n, std::max(1, kGroupRow / pixels));
  const int groups = (n + group - 1) / group;
  const int taps = st.taps();
  const int64_t weights = int64_t{st.out_c} * taps;
  std::vector<std::vector<int64_t>> partial(plan.weight ? threads : 0, std::vector<int64_t>(weights, 0));
  // The input gradient goes to the spare buffer, which then becomes the error. Its
  // norm, masked by the outputs of the stage in front (the ReLU mask of a conv, or a
  // pool's outputs, which the conv in front of the pool reads as its mask), is formed as
  // the kernels write it, for that stage to take (MaskedMaxAbs's pass, saved).
  int64_t* input_error = plan.input_grad ? GrowTo(&spare_error_, n * in_count) : nullptr;
  const StageKind front = s > 0 ? model_->stages[s - 1].kind : StageKind::kLinear;
  const bool front_masks = front == StageKind::kConv || front == StageKind::kMaxPool;
  const uint8_t* front_mask = plan.input_grad && front_masks ? ReluMask(s - 1) : nullptr;
  std::vector<uint64_t> group_max(groups, 0);
#pragma omp parallel num_threads(threads)
  {
    const int64_t row = int64_t{group} * pixels;
    // Scratch, every byte written before it is read: not zeroed. d_rows is [out_c]
    // [samples x pixels], col_rows [taps][samples x pixels].
    auto d_rows = std::make_unique_for_overwrite<int16_t[]>(group > 1 ? st.out_c * row : 0);
    auto col = std::make_unique_for_overwrite<uint8_t[]>(st.kind == StageKind::kConv ? int64_t{taps} * pixels : 0);
    auto col_rows = std::make_unique_for_overwrite<uint8_t[]>(plan.weight && group > 1 ? taps * row : 0);
    auto dcol = std::make_unique_for_overwrite<int32_t[]>(plan.input_grad ? InputGradientScratch(st, group) : 0);
#pragma omp for schedule(static)
    for (int k = 0; k < groups; ++k) {
      const int first = k * group, count = std::min(group, n - first);
      const int16_t* d = GroupErrorRows(st, d16 + first * out_count, count, d_rows.get());
      if (plan.weight) {
        const uint8_t* rows = GroupInputRows(st, x + first * in_count, count, col.get(), col_rows.get());
        AccumulateWeightGradientRows(d, rows, st.out_c, taps, int64_t{count} * pixels,
                                     partial[omp_get_thread_num()].data());
      }
      if (plan.input_grad) {
        InputGradientGroup(st, d, count, dcol.get(), input_error + first * in_count,
                           front_mask == nullptr ? nullptr : front_mask + first * in_count, &group_max[k]);
      }
    }
  }
  if (plan.weight) {
    for (TrainedTensor& t : trained_) {
      if (t.stage != s || t.role != TensorRole::kWeight) continue;
      t.gradient.assign(weights, 0);
      for (const std::vector<int64_t>& g : partial) {
        for (int64_t k = 0; k < weights; ++k) t.gradient[k] += g[k];
      }
      t.gradient_exp = d_exp - kWeightMasterFractionBits;
    }
  }
  if (plan.input_grad) {
    error->swap(spare_error_);
    *error_exp = d_exp - in_exp;
    if (front_masks) {
      input_error_max_ = *std::max_element(group_max.begin(), group_max.end());
      input_error_max_of_ = s - 1;
    }
  }
}

// error: dL/d(stage output) per sample at *error_exp (int64, n x out_count); on
// return the error at the stage's input (if plan_[s].input_grad). With a tiling max
// pool behind the stage, the error is the pool's (one value per window, at its argmax,
// 0 elsewhere), so everything up to D is formed at the pool's resolution and D is
// spread to the windows at the end: the same values without the stage-sized int64
// error. The pool's output is the stage's output at each argmax.
void IntTrainer::BackwardParameterStage(int s, int n, int pool, std::vector<int64_t>* error, int* error_exp) {
  const StageError e = RoundStageError(s, n, pool, *error, *error_exp);
  BatchNormGradients(s, n, e);
  const StagePlan& plan = plan_[s];
  if (!plan.weight && !plan.input_grad) return;
  int d_exp = 0;
  const int16_t* d16 = AccumulatorError(s, n, e, &d_exp);
  WeightAndInputGradients(s, n, d16, d_exp, error, error_exp);
}

void IntTrainer::Backward(std::span<const int64_t> output_grad, int exponent) {
  const int stages = static_cast<int>(model_->stages.size());
  if (static_cast<int64_t>(output_grad.size()) != int64_t{batch_} * model_->outputs()) {
    throw std::invalid_argument("IntTrainer::Backward: gradient of " + std::to_string(output_grad.size()) +
                                " values for a batch of " + std::to_string(batch_));
  }
  for (TrainedTensor& t : trained_) t.gradient.clear();
  if (first_stage_ < 0) return;
  std::vector<int64_t>& error = error_;
  int pooled_error_of = -1;  // the max pool whose error the next stage takes, if any
  input_error_max_of_ = -1;
  std::copy(output_grad.begin(), output_grad.end(), GrowTo(&error, output_grad.size()));
  int error_exp = exponent;
  const int n = batch_;
  for (int s = stages - 1; s >= first_stage_; --s) {
    const Stage& st = model_->stages[s];
    switch (st.kind) {
      case StageKind::kConv:
      case StageKind::kLinear:
        BackwardParameterStage(s, n, pooled_error_of, &error, &error_exp);
        pooled_error_of = -1;
        break;
      case StageKind::kMaxPool: {
        if (s == first_stage_) break;  // nothing in front reads its input gradient
        if (model_->stages[s - 1].kind == StageKind::kConv && PoolTilesItsInput(st)) {
          pooled_error_of = s;  // the conv in front takes the pool's error as it is
          break;
        }
        int64_t* dx = GrowTo(&spare_error_, n * st.in_count());
#pragma omp parallel for num_threads(config_.threads) schedule(static)
        for (int i = 0; i < n; ++i) {
          MaxPoolBackward(st, error.data() + i * st.out_count(), argmax_[s].data() + i * st.out_count(),
                          dx + i * st.in_count());
        }
        error.swap(spare_error_);
        break;
      }
      case StageKind::kDropout: {
        const bool active = output_exp_[s] != (s == 0 ? st.in_exp : output_exp_[s - 1]);
        if (!active) break;
        const int64_t count = st.in_count();
        const DropoutScale scale = DropoutScaleOf(st.dropout_drop_q31);
        // y = x multiplier 2^(exp_gain - shift) on kept elements (the forward's rounding
        // passes straight through). The error is a sum of int8 x int16 products over the
        // outputs, far below 2^48, so times a 15-bit multiplier it stays inside int64.
#pragma omp parallel num_threads(config_.threads)
        {
          std::vector<uint8_t> keep(count);
#pragma omp for schedule(static)
          for (int i = 0; i < n; ++i) {
            DropoutKeepMask(st.dropout_drop_q31, config_.dropout_seed, step_, i, count, keep.data());
            int64_t* e = error.data() + i * count;
            for (int64_t f = 0; f < count; ++f) e[f] = keep[f] != 0 ? e[f] * scale.multiplier : 0;
          }
        }
        error_exp += scale.exp_gain - scale.shift;
        break;
      }
    }
  }
}

void IntTrainer::AdamStep(std::span<const LearningRates> rates) {
  if (rates.size() != trained_.size()) {
    throw std::invalid_argument("IntTrainer::AdamStep: " + std::to_string(rates.size()) + " learning rates for " +
                                std::to_string(trained_.size()) + " trained tensors");
  }
  for (size_t k = 0; k < trained_.size(); ++k) {
    const TrainedTensor& t = trained_[k];
    if (t.gradient.empty()) continue;
    adam_[k].Step(Master(t), {t.gradient, t.gradient_exp}, rates[k], config_.threads);
    if (t.role == TensorRole::kWeight) RefreshWeights(model_->stages[t.stage]);
  }
}

void IntTrainer::SgdStep(int lr_exp) {
  for (const TrainedTensor& t : trained_) {
    if (t.gradient.empty()) continue;
    quant::SgdStep(Master(t), {t.gradient, t.gradient_exp}, lr_exp);
    if (t.role == TensorRole::kWeight) RefreshWeights(model_->stages[t.stage]);
  }
}

}  // namespace nanotune::quant
