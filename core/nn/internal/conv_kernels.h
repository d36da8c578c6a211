#pragma once
// Direct convolution: the fast forward path of ConvForward and Network::Predict.
//
// Why not im2col + GEMM: at batch 1 the GEMMs are tiny (the last Frontnet conv is
// M = 128, K = 1152, N = 15) and the im2col copy costs about as much as the arithmetic.
// Here every output pixel reads its receptive field straight from the input:
//  - Activations are pixel-major with a zero border (PixelMajorActivation): the
//    C channels of one pixel are contiguous, so for one kernel row kh the taps
//    (kw, ci) of a pixel are k * Cin contiguous floats, and padding needs no branches.
//  - Weights are repacked once per layer (PackedConvWeights): the weights of a
//    group of 16 * B consecutive output channels for one (kh, kw, ci) are B vectors.
//  - The inner kernel holds an R pixels x 16 * B output channels tile of
//    accumulators in registers; per (kh, kw, ci) it broadcasts one input value per
//    pixel and does R * B vector multiply-adds. A tile's pixels may lie anywhere
//    (across rows and samples), so every kernel size, stride and padding runs the
//    same code, with no work wasted on narrow feature maps.
//  - For inference the batch norm is folded into a per-channel scale and shift,
//    and a following ReLU and 2x2 max-pool are applied as the tile is written.
// The tile kernels come from the CPU level's KernelTable (kernel_table.h): AVX-512,
// AVX2 (16 lanes as two registers) or a portable 16-lane type; the weight packing
// (16 * blocks channels per group) is the same at every level.
// Every output value is one dot product summed in a fixed order (kh, kw, ci) and
// then scaled, shifted and clamped, whatever the tiling or the thread count: the
// results are the same bits with 1 or 2 threads.

#include <cstdint>

#include "core/nn/internal/activation.h"
#include "core/nn/model_spec.h"
#include "core/nn/tensor.h"

namespace nanotune::nn {

// Per-output-channel affine map and ReLU applied as a conv's output is written:
// y = max(0, scale * conv + shift). Used by inference with batch norm folded in.
struct ConvEpilogue {
  const float* scale = nullptr;  // null: 1
  const float* shift = nullptr;  // null: 0 (the conv bias is added separately)
  bool relu = false;
};

// The per-channel y = scale * conv + shift that `epilogue` and the conv bias (null:
// none) give together, the bias folded into shift, for channels [0, channels).
void FoldEpilogue(const ConvEpilogue& epilogue, const float* bias, int channels, float* scale, float* shift);

// Feature maps stored pixel-major, (N, H + 2 pad, W + 2 pad, C), with a zero border
// of `pad` pixels around each map. The border is zero after every Resize; kernels
// write only the interior, so it stays zero when a buffer is reused. Kernels may read
// up to kReadSlack floats past the last pixel (the weight gradient's last tile of
// channels), which the buffer holds.
class PixelMajorActivation {
 public:
  static constexpr int64_t kReadSlack = 16;

  // The interior's contents are unspecified afterwards. (`threads` zero the borders.)
  void Resize(int batch, FeatureShape shape, int pad, int threads = 1);

  int batch() const { return batch_; }
  const FeatureShape& shape() const { return shape_; }
  int pad() const { return pad_; }
  int64_t pixel_stride() const { return shape_.c; }
  int64_t row_stride() const { return int64_t{shape_.w + 2 * pad_} * shape_.c; }
  int64_t sample_stride() const { return row_stride() * (shape_.h + 2 * pad_); }
  int64_t bytes() const { return static_cast<int64_t>(data_.size() * sizeof(float)); }

  // Channel 0 of pixel (h, w) of sample n; h and w may reach into the border (>= -pad).
  float* at(int n, int h, int w) { return data_.data() + offset(n, h, w); }
  const float* at(int n, int h, int w) const { return data_.data() + offset(n, h, w); }

 private:
  int64_t offset(int n, int h, int w) const {
    return n * sample_stride() + (h + pad_) * row_stride() + (w + pad_) * pixel_stride();
  }
  int batch_ = 0;
  FeatureShape shape_;
  int pad_ = 0;
  Tensor::Storage data_;
};

// NCHW images or channel-major activations -> pixel-major with a `pad` border, and back.
void ToPixelMajor(const Tensor& nchw, int pad, PixelMajorActivation* out);
void ToPixelMajor(const BatchActivation& x, int pad, PixelMajorActivation* out, int threads = 1);
void ToChannelMajor(const PixelMajorActivation& x, BatchActivation* out, int threads = 1);

// Conv weights [cout][cin][kh][kw] (row-major) repacked for DirectConv: output
// channels in groups of 16 * blocks(); per group, [kh][kw][cin][16 * blocks()],
// zero past cout.
class PackedConvWeights {
 public:
  void Pack(const LayerSpec& spec, const float* weight, int threads = 1);
  // Any kernel of kernel_h x kernel_w taps (the stride-2 input gradient's pieces).
  void Pack(int cout, int cin, int kernel_h, int kernel_w, const float* weight, int threads = 1);
  // The same with weight (co, ci) at tap t (row-major in the kernel) read at
  // weight[co * co_stride + ci * ci_stride + tap_offsets[t]]: weights read flipped, in
  // pieces or with their channels swapped (the input gradients') are packed in one pass.
  void Pack(int cout, int cin, int taps, const float* weight, int64_t co_stride, int64_t ci_stride,
            const int64_t* tap_offsets, int threads = 1);

  bool empty() const { return groups_ == 0; }
  int blocks() const { return blocks_; }
  int group_channels() const { return 16 * blocks_; }
  int groups() const { return groups_; }
  int64_t group_size() const { return group_size_; }
  const float* group(int g) const { return data_.data() + g * group_size_; }

 private:
  int blocks_ = 0;
  int groups_ = 0;
  int64_t group_size_ = 0;
  Tensor::Storage data_;
};

// The most pixels a level's direct-conv tile holds.
inline constexpr int kMaxTilePixels = 16;

// Tiles of (nearly) equal size over `units` output units, as few as tiles of at most
// `max_units` allow.
struct TilePlan {
  int tile_units;
  int64_t tiles;
};
TilePlan BalancedTiles(int64_t units, int max_units);

// y = epilogue(conv(x) + bias) for the conv `spec` (see ConvEpilogue), with x
// padded by at least spec.padding. The pixel-major output is resized with
// `out_pad` (the padding its consumer needs); the channel-major one with none.
// With `pool` (a max-pool that CanFuseMaxPool, on this conv's output) the pixel-major
// y is the pooled map: the pool is applied as the tiles are written.
void DirectConv(const LayerSpec& spec, const PackedConvWeights& weights, const float* bias,
                const ConvEpilogue& epilogue, const PixelMajorActivation& x, int out_pad,
                PixelMajorActivation* y, int threads, const LayerSpec* pool = nullptr);
void DirectConv(const LayerSpec& spec, const PackedConvWeights& weights, const float* bias,
                const ConvEpilogue& epilogue, const PixelMajorActivation& x, BatchActivation* y,
                int threads);

// Whether DirectConv can apply this max-pool (2x2, stride 2) as it writes its output.
bool CanFuseMaxPool(const LayerSpec& pool);

// Max-pool `spec` (square kernel, stride, no padding) on pixel-major maps; the
// first maximum of a window wins, as in MaxPool2d.
void MaxPoolPixelMajor(const LayerSpec& spec, const PixelMajorActivation& x, int out_pad,
                       PixelMajorActivation* y, int threads);

}  // namespace nanotune::nn
