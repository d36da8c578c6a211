#pragma once
// The SIMD kernels of core/nn, one table per CPU level (core/util/cpu_isa.h), chosen
// once per process from ActiveIsa(): one binary runs on every x86-64 and uses what
// the CPU has. Each level's kernels live in their own translation unit compiled with
// that level's target flags (kernels_avx512.cc, kernels_avx2.cc, kernels_portable.cc;
// see cmake/NanotuneIsa.cmake); everything else is compiled for baseline x86-64.
//
// Why the tables hold only plain functions over raw pointers: an inline function or
// template instantiated in an AVX-512 unit and also elsewhere would be merged by the
// linker, and the baseline code could end up calling AVX-512 instructions. So the
// level units include no project headers but this one, keep their code in an
// anonymous namespace, and rename Eigen's namespace for their GEMMs
// (cmake/check_isa_symbols.sh, ctest isa_symbols, checks the objects share no symbols).
//
// Float kernels agree across levels within the float tests' error bounds; every
// level sums each output in the same fixed order whatever the thread count.

#include <cstdint>

#include "core/util/cpu_isa.h"

namespace nanotune::nn {

// One register tile of the direct convolution (conv_kernels.h): R pixels x 16 * B
// output channels, summed over the taps (kh, kw, ci).
struct TileArgs {
  const float* const* in;  // per pixel: its receptive field's top-left input, channel 0
  float* const* out;       // per output unit (pixel or pool window): where its channels go
  const float* weights;    // the group's packed weights
  const float* scale;      // the group's epilogue, one value per output channel
  const float* shift;
  int64_t row_stride;      // floats between input rows
  int kernel;
  int row_taps;            // kernel * cin: the contiguous (kw, ci) inputs of one kernel row
  int out_channels;        // valid output channels of the group (<= 16 * B)
  bool relu;
};
using TileKernel = void (*)(const TileArgs&);

// One tile of a convolution's weight gradient (conv2d.cc), summed over pixels from
// pixel-major input and output gradient: for R output channels r and 16 * B
// consecutive taps t of one kernel row (taps (kw, ci), contiguous in the input),
// out[r * out_stride + t] = sum over the pixels p, in order, of dy[p][r] * x[p][t].
struct WeightGradTileArgs {
  const float* x;               // the tile's first tap, for the pixel at offset 0
  const int64_t* x_rows;        // per output row: where its first pixel's taps start, from x
  int64_t x_step;               // floats between neighbouring pixels of a row in x
  const float* dy;              // the tile's first channel, for the pixel at offset 0
  const int64_t* dy_rows;       // per output row: where its first pixel's gradient starts
  int64_t dy_step;              // floats between neighbouring pixels of a row in dy
  int rows;
  int row_pixels;
  float* out;
  int64_t out_stride;
  int channels;                 // valid output channels (<= R): the rows of out written
};
using WeightGradKernel = void (*)(const WeightGradTileArgs&);

// The weight gradient of a conv with one input channel, with pixels in the vector
// lanes (conv2d.cc: the first conv, whose kernel rows of cin = 1 taps fill no
// vector): for C output channels c and T taps t of one kernel row, lane l of
// out[(c * T + t) * 16 + l] = the sum, over the rows r in order and the pixels
// p = 16 i + l of each row in order, of dy_rows[r][c * dy_channel + p] *
// x_rows[r][tap_offsets[t] + p].
struct PixelLaneWeightGradArgs {
  const float* const* x_rows;
  const int64_t* tap_offsets;  // T of them
  const float* const* dy_rows;
  int64_t dy_channel;          // floats between the output channels' rows
  int rows;
  int row_pixels;              // a multiple of 16
  float* out;
};
using PixelLaneWeightGradKernel = void (*)(const PixelLaneWeightGradArgs&);
inline constexpr int kMaxPixelLaneTaps = 5;

// The forward of a conv with one input channel into channel-major output, with pixels
// in the vector lanes (conv2d.cc): C output channels c x 16 * V consecutive pixels p
// of one output row, each value summed over the taps (kh, kw) in that order, then
// scaled, shifted and clamped:
//   out[c * out_channel + p] = epilogue(sum of weights[c * k * k + kh * k + kw] *
//                                       x_rows[kh][tap_offsets[kw] + p]).
struct PixelLaneConvArgs {
  const float* const* x_rows;  // per kernel row: the input row under the tile's first pixel
  const int64_t* tap_offsets;  // per tap of a kernel row
  int kernel;                  // k
  const float* weights;        // the tile's first channel, [c][kh][kw]
  const float* scale;          // the tile's first channel's epilogue
  const float* shift;
  bool relu;
  float* out;                  // the tile's first channel and pixel
  int64_t out_channel;         // floats between the output channels' rows
};
using PixelLaneConvKernel = void (*)(const PixelLaneConvArgs&);

// C = op(A) op(B), all row-major: C is m x n (leading dimension ldc), op(A) m x k,
// op(B) k x n; a transposed operand is stored as its transpose (A as k x m).
struct GemmArgs {
  int m, n, k;
  const float* a;
  int64_t lda;
  bool transpose_a;
  const float* b;
  int64_t ldb;
  bool transpose_b;
  float* c;
  int64_t ldc;
};

// Batch norm's input gradient for one channel of `count` values, with batch statistics:
// g = scale * (g - mean_g - (x - mean) * invstd * mean_g_xhat).
struct BatchNormGradArgs {
  const float* x;
  int64_t count;
  float mean, invstd, scale, mean_g, mean_g_xhat;
};

// Long reductions sum float blocks of this many values, and the block sums in double.
inline constexpr int64_t kReductionBlock = 512;

struct KernelTable {
  Isa isa;

  // Direct convolution. Output-channel vector blocks (of 16) per group for `cout`
  // channels; the most output units (pixels, or pool windows of `window_pixels`) a
  // tile of `blocks` holds; and that tile's kernel, for 1 <= units <= that most.
  int (*blocks_for)(int cout);
  int (*max_tile_units)(int blocks, int window_pixels);
  TileKernel (*tile_kernel)(int blocks, int window_pixels, int units);

  // Direct weight gradient: tiles of wgrad_channels (R) output channels x 16 * B taps,
  // B = wgrad_blocks_for(a kernel row's taps / 16) (a divisor of it); the kernel reads
  // R channels of dy per pixel, so past the last channel it reads R - 1 more floats.
  // wgrad_channels 0: the level has none (im2col + GEMM).
  int wgrad_channels;
  int (*wgrad_blocks_for)(int row_vectors);
  WeightGradKernel (*wgrad_kernel)(int blocks);

  // The one-input-channel weight gradient: lane_wgrad_kernel(C, T) for
  // 1 <= C <= lane_wgrad_channels, 1 <= T <= lane_wgrad_taps (the tiles the level's
  // registers hold; at most kMaxPixelLaneTaps). lane_wgrad_channels 0: the level has
  // none (im2col + GEMM).
  int lane_wgrad_channels;
  int lane_wgrad_taps;
  PixelLaneWeightGradKernel (*lane_wgrad_kernel)(int channels, int taps);

  // The one-input-channel forward: lane_conv_kernel(C, V) for 1 <= C <=
  // lane_conv_channels, 1 <= V <= lane_conv_vectors. lane_conv_channels 0: none (the
  // direct tiles and a transpose).
  int lane_conv_channels;
  int lane_conv_vectors;
  PixelLaneConvKernel (*lane_conv_kernel)(int channels, int vectors);

  // dst[j * dst_stride + i] = src[i * src_stride + j] for i < rows, j < cols.
  void (*transpose)(const float* src, int64_t src_stride, int rows, int cols, float* dst, int64_t dst_stride);

  // dst[i] = src[2 i] and dst[2 i] += src[i] for i < count: stride-2 im2col / col2im rows.
  void (*gather_even)(const float* src, int count, float* dst);
  void (*scatter_add_even)(const float* src, int count, float* dst);

  // mask bit i = (values[i] > 0) (mask words zeroed past the data); and
  // out[i] = bit i ? in[i] * scale : 0 (out may alias in). See mask_kernels.h.
  void (*pack_positive)(const float* values, int64_t count, uint64_t* mask);
  void (*apply_mask)(const uint64_t* mask, const float* in, float scale, int64_t count, float* out);

  // 2x2 / stride-2 max-pool of `outputs` outputs (any count) from input rows r0 and r1,
  // writing per 16 outputs one word of 2-bit argmax codes (kh * 2 + kw, output k at
  // bits 2k, zero past the row's last output; the first maximum wins), and its
  // backward. pool_vector: outputs per code word (16), or 0 where the level has none.
  int pool_vector;
  void (*max_pool_2x2)(const float* r0, const float* r1, int outputs, float* out, uint32_t* codes);
  // The same pool over v = x * scale + shift (one fused multiply-add) of rows of x:
  // out[k] = window k's largest v (not clamped), x_at_max[k] = the x it came from.
  void (*affine_max_pool_2x2)(const float* r0, const float* r1, float scale, float shift, int outputs, float* out,
                              float* x_at_max, uint32_t* codes);
  void (*max_pool_2x2_backward)(const uint32_t* codes, const float* g, int outputs, float* r0, float* r1);

  // Eigen's GEMM compiled for this level.
  void (*gemm)(const GemmArgs& args);

  // The reductions of reductions.h, and batch norm's per-channel loops:
  // out = in * scale + shift (clamped at zero with relu; out may alias in), its
  // input gradient with batch statistics, and values *= scale.
  double (*sum)(const float* x, int64_t n);
  double (*sum_squared_deviations)(const float* x, float c, int64_t n);
  double (*sum_product_deviations)(const float* g, const float* x, float c, int64_t n);
  void (*affine)(const float* in, float scale, float shift, bool relu, int64_t n, float* out);
  void (*batch_norm_input_grad)(const BatchNormGradArgs& args, float* g);
  void (*scale)(float scale, int64_t n, float* values);
  // dst[i] += src[i]: stride-1 col2im rows, and the chunks' partial weight gradients.
  void (*add)(const float* src, int64_t n, float* dst);
};

// The table of ActiveIsa() (throws as ActiveIsa() does on a bad NANOTUNE_ISA).
const KernelTable& Kernels();

// The table of `isa`, or null when this CPU cannot run it: tests run every level.
const KernelTable* KernelsFor(Isa isa);

// Makes Kernels() return `isa`'s table (which this CPU must have) until the next call;
// for tests, which loop over the levels. Not to be called while kernels run.
void SetKernelsForTesting(Isa isa);

// The levels' tables, each defined in its own unit.
const KernelTable& Avx512KernelTable();
const KernelTable& Avx2KernelTable();
const KernelTable& PortableKernelTable();

}  // namespace nanotune::nn
