#include "core/nn/internal/conv2d.h"

#include <algorithm>
#include <cassert>
#include <vector>


#include "core/nn/internal/conv_kernels.h"
#include "core/nn/internal/kernel_table.h"
#include "core/nn/internal/parallel.h"
#include "core/nn/internal/reductions.h"

namespace nanotune::nn {
namespace {

struct ConvGeometry {
  int cin, hin, win, cout, hout, wout, k, stride, pad;
  int64_t in_pixels() const { return int64_t{hin} * win; }
  int64_t out_pixels() const { return int64_t{hout} * wout; }
  int64_t patch() const { return int64_t{cin} * k * k; }
};

ConvGeometry GeometryOf(const LayerSpec& spec) {
  return {spec.input.c, spec.input.h, spec.input.w, spec.output.c, spec.output.h, spec.output.w,
          spec.kernel,  spec.stride,  spec.padding};
}

// Output columns ow whose input column iw = ow * stride - pad + kw lies inside [0, win).
struct ValidRange {
  int begin, end;
};
ValidRange ValidColumns(int kw, int stride, int pad, int win, int wout) {
  // iw >= 0  <=>  ow >= ceil((pad - kw) / stride);  iw < win  <=>  ow <= (win - 1 + pad - kw) / stride
  const int lo_num = pad - kw;
  const int begin = lo_num <= 0 ? 0 : (lo_num + stride - 1) / stride;
  const int hi_num = win - 1 + pad - kw;
  const int end = hi_num < 0 ? 0 : std::min(wout, hi_num / stride + 1);
  return {std::min(begin, end), end};
}

// Samples [n0, n1) of x -> col [patch, (n1-n0) * out_pixels], row-major.
void Im2Col(const ConvGeometry& g, const BatchActivation& x, int n0, int n1, float* col) {
  const KernelTable& kernels = Kernels();
  const int64_t cols = (n1 - n0) * g.out_pixels();
  const int64_t x_channel = x.per_channel();
  for (int ci = 0; ci < g.cin; ++ci) {
    for (int kh = 0; kh < g.k; ++kh) {
      for (int kw = 0; kw < g.k; ++kw) {
        const ValidRange valid = ValidColumns(kw, g.stride, g.pad, g.win, g.wout);
        float* dst = col + ((int64_t{ci} * g.k + kh) * g.k + kw) * cols;
        for (int n = n0; n < n1; ++n) {
          const float* src = x.data() + ci * x_channel + n * g.in_pixels();
          for (int oh = 0; oh < g.hout; ++oh, dst += g.wout) {
            const int ih = oh * g.stride - g.pad + kh;
            if (ih < 0 || ih >= g.hin) {
              std::fill(dst, dst + g.wout, 0.0f);
              continue;
            }
            const float* src_row = src + int64_t{ih} * g.win + (kw - g.pad);
            std::fill(dst, dst + valid.begin, 0.0f);
            if (g.stride == 1) {
              std::copy(src_row + valid.begin, src_row + valid.end, dst + valid.begin);
            } else {
              if (g.stride == 2) {
                kernels.gather_even(src_row + 2 * valid.begin, valid.end - valid.begin, dst + valid.begin);
              } else {
                for (int ow = valid.begin; ow < valid.end; ++ow) dst[ow] = src_row[ow * g.stride];
              }
            }
            std::fill(dst + valid.end, dst + g.wout, 0.0f);
          }
        }
      }
    }
  }
}

// dx[samples n0..n1) += col2im(dcol). dx must be zero there beforehand.
void Col2ImAdd(const ConvGeometry& g, const float* dcol, int n0, int n1, BatchActivation* dx) {
  const KernelTable& kernels = Kernels();
  const int64_t cols = (n1 - n0) * g.out_pixels();
  const int64_t x_channel = dx->per_channel();
  for (int ci = 0; ci < g.cin; ++ci) {
    for (int kh = 0; kh < g.k; ++kh) {
      for (int kw = 0; kw < g.k; ++kw) {
        const ValidRange valid = ValidColumns(kw, g.stride, g.pad, g.win, g.wout);
        const float* src = dcol + ((int64_t{ci} * g.k + kh) * g.k + kw) * cols;
        for (int n = n0; n < n1; ++n) {
          float* dst = dx->data() + ci * x_channel + n * g.in_pixels();
          for (int oh = 0; oh < g.hout; ++oh, src += g.wout) {
            const int ih = oh * g.stride - g.pad + kh;
            if (ih < 0 || ih >= g.hin) continue;
            float* dst_row = dst + int64_t{ih} * g.win + (kw - g.pad);
            if (g.stride == 1) {
              kernels.add(src + valid.begin, valid.end - valid.begin, dst_row + valid.begin);
            } else {
              if (g.stride == 2) {
                kernels.scatter_add_even(src + valid.begin, valid.end - valid.begin, dst_row + 2 * valid.begin);
              } else {
                for (int ow = valid.begin; ow < valid.end; ++ow) dst_row[ow * g.stride] += src[ow];
              }
            }
          }
        }
      }
    }
  }
}

// Samples cut into chunks of about `target_columns` output pixels, whatever the thread
// count, and at least `min_chunks` per batch where it has as many samples. The
// backward's chunks are wider (its weight-gradient GEMMs reduce over the columns, and
// every chunk adds one more partial weight gradient to sum).
struct Chunking {
  int samples_per_chunk;
  int64_t chunks;
  Chunking(int batch, int64_t out_pixels, int64_t target_columns = 128, int min_chunks = 1)
      : samples_per_chunk(std::min(SamplesPerChunk(out_pixels, target_columns), std::max(1, batch / min_chunks))),
        chunks((batch + samples_per_chunk - 1) / samples_per_chunk) {}
  int begin(int64_t chunk) const { return static_cast<int>(chunk * samples_per_chunk); }
  int end(int64_t chunk, int batch) const {
    return std::min(batch, static_cast<int>((chunk + 1) * samples_per_chunk));
  }
};

// One scratch buffer per thread, grown on demand and reused across calls.
Tensor::Storage& ThreadScratch(int slot, int64_t size) {
  thread_local Tensor::Storage buffers[2];
  Tensor::Storage& buffer = buffers[slot];
  if (static_cast<int64_t>(buffer.size()) < size) buffer.resize(size);
  return buffer;
}

// Whether the level's direct weight gradient runs this conv: every kernel row's taps
// (kw, ci) must fill whole vectors (all Frontnet convs but features.0, cin 1).
bool UsesDirectWeightGradient(const KernelTable& kernels, const ConvGeometry& g) {
  return kernels.wgrad_channels > 0 && (int64_t{g.k} * g.cin) % 16 == 0;
}

// The padding of dy that makes a stride-1 conv's input gradient a conv of dy: k - 1 - pad.
int TransposedPadding(const ConvGeometry& g) { return g.k - 1 - g.pad; }

// Whether the input gradient runs as a direct convolution (DirectInputGradient): the
// direct kernels exist above the portable level, and a stride-1 conv's input gradient
// is itself a stride-1 conv.
bool UsesDirectInputGradient(const KernelTable& kernels, const ConvGeometry& g) {
  return kernels.isa != Isa::kPortable && g.stride == 1 && TransposedPadding(g) >= 0;
}

// Offsets of the output rows' first pixels, for samples [0, batch) of `map` (hout rows
// per sample, `stride` input rows apart, starting `pad` rows and columns inside the
// border), from its sample 0's corner at (-pad, -pad).
void RowOffsets(const PixelMajorActivation& map, int batch, int rows, int stride, int pad,
                std::vector<int64_t>* offsets) {
  const float* const origin = map.at(0, -pad, -pad);
  offsets->resize(int64_t{batch} * rows);
  for (int n = 0; n < batch; ++n) {
    for (int r = 0; r < rows; ++r) (*offsets)[n * rows + r] = map.at(n, r * stride - pad, -pad) - origin;
  }
}

// dW [cout][cin][k][k] from the pixel-major output gradient and a pixel-major copy of
// x, in the level's tiles (WeightGradTileArgs). Why not im2col + GEMM: the copy of x
// into columns cost nearly as much as the GEMM, and a pixel-major input holds every
// kernel row's taps contiguously already. Each chunk of samples sums its pixels into
// its own partial, and the partials are added in chunk order: the same bits with 1
// or 2 threads.
void DirectWeightGradient(const ConvGeometry& g, const Chunking& chunking, const BatchActivation& x,
                          const PixelMajorActivation& dy, int threads, float* dw) {
  const KernelTable& kernels = Kernels();
  const int batch = dy.batch();
  const int channels = kernels.wgrad_channels;
  const int64_t row_taps = int64_t{g.k} * g.cin;
  const int row_vectors = static_cast<int>(row_taps / 16);
  const int blocks = kernels.wgrad_blocks_for(row_vectors);
  const WeightGradKernel kernel = kernels.wgrad_kernel(blocks);
  assert(kernel != nullptr && row_vectors % blocks == 0 && channels <= PixelMajorActivation::kReadSlack);
  const int tiles_per_row = row_vectors / blocks;
  const int channel_blocks = (g.cout + channels - 1) / channels;
  const int64_t patch = g.patch();
  const int64_t weight_size = g.cout * patch;

  // (Reused across calls. The workers must see them through the pointers below, not
  // as their own thread_locals.)
  thread_local PixelMajorActivation padded;
  thread_local std::vector<int64_t> x_row_buffer, dy_row_buffer;
  thread_local Tensor::Storage partial_buffer;
  ToPixelMajor(x, g.pad, &padded, threads);
  RowOffsets(padded, batch, g.hout, g.stride, g.pad, &x_row_buffer);
  RowOffsets(dy, batch, g.hout, 1, 0, &dy_row_buffer);
  const float* const x_origin = padded.at(0, -g.pad, -g.pad);
  const float* const dy_origin = dy.at(0, 0, 0);
  const int64_t* const x_rows = x_row_buffer.data();
  const int64_t* const dy_rows = dy_row_buffer.data();
  const int64_t x_row_stride = padded.row_stride();
  if (static_cast<int64_t>(partial_buffer.size()) < chunking.chunks * weight_size) {
    partial_buffer.resize(chunking.chunks * weight_size);
  }
  // partial [chunk][cout][kh][kw][ci]: the taps in the input's order.
  float* const partial = partial_buffer.data();
  ParallelFor(chunking.chunks * channel_blocks, threads, [&](int64_t task) {
    const int64_t chunk = task / channel_blocks;
    const int co = static_cast<int>(task % channel_blocks) * channels;
    const int64_t first_row = int64_t{chunking.begin(chunk)} * g.hout;
    const int rows = (chunking.end(chunk, batch) - chunking.begin(chunk)) * g.hout;
    for (int kh = 0; kh < g.k; ++kh) {
      for (int t = 0; t < tiles_per_row; ++t) {
        const int64_t tap = kh * row_taps + int64_t{t} * 16 * blocks;
        kernel({x_origin + kh * x_row_stride + t * 16 * blocks, x_rows + first_row, int64_t{g.stride} * g.cin,
                dy_origin + co, dy_rows + first_row, g.cout, rows, g.wout,
                partial + chunk * weight_size + co * patch + tap, patch, std::min(channels, g.cout - co)});
      }
    }
  });
  // Per output channel: the chunks' partials added in chunk order into chunk 0's,
  // then [kh][kw][ci] -> [ci][kh][kw].
  const int taps = g.k * g.k;
  ParallelFor(g.cout, threads, [&](int64_t co) {
    float* sum = partial + co * patch;
    for (int64_t c = 1; c < chunking.chunks; ++c) kernels.add(sum + c * weight_size, patch, sum);
    float* dst = dw + co * patch;
    for (int t = 0; t < taps; ++t) {
      for (int ci = 0; ci < g.cin; ++ci) dst[int64_t{ci} * taps + t] = sum[int64_t{t} * g.cin + ci];
    }
  });
}

// dx of a stride-1 conv as the direct convolution of dy (padded by k - 1 - pad) with
// the weights flipped in space and with input and output channels swapped: the
// forward's fast kernels, with no col2im and no zeroing of dx.
void DirectInputGradient(const LayerSpec& spec, const float* weight, const PixelMajorActivation& dy,
                         BatchActivation* dx, int threads) {
  const int cin = spec.input.c, cout = spec.output.c, k = spec.kernel;
  LayerSpec transposed;
  transposed.kind = LayerKind::kConv2d;
  transposed.input = spec.output;
  transposed.output = spec.input;
  transposed.kernel = k;
  transposed.padding = TransposedPadding(GeometryOf(spec));
  assert(spec.stride == 1 && dy.pad() == transposed.padding);
  thread_local Tensor::Storage flipped;
  thread_local PackedConvWeights packed;
  flipped.resize(int64_t{cin} * cout * k * k);
  for (int co = 0; co < cout; ++co) {
    for (int ci = 0; ci < cin; ++ci) {
      const float* src = weight + (int64_t{co} * cin + ci) * k * k;
      float* dst = flipped.data() + (int64_t{ci} * cout + co) * k * k;
      for (int t = 0; t < k * k; ++t) dst[k * k - 1 - t] = src[t];
    }
  }
  packed.Pack(transposed, flipped.data());
  DirectConv(transposed, packed, nullptr, {}, dy, dx, threads);
}

}  // namespace

void ConvForward(const LayerSpec& spec, const float* weight, const float* bias,
                 const BatchActivation& x, BatchActivation* y, int threads,
                 const ConvEpilogue& epilogue) {
  const KernelTable& kernels = Kernels();
  if (kernels.isa != Isa::kPortable) {
    // The direct kernels (conv_kernels.h) beat im2col + GEMM at every Frontnet shape
    // once the tiles are SIMD; the portable level keeps im2col + Eigen's SSE2 GEMM.
    thread_local PixelMajorActivation padded;
    thread_local PackedConvWeights packed;
    // (A parallel region costs more than the copy for all but the largest inputs.)
    ToPixelMajor(x, spec.padding, &padded, x.size() >= (int64_t{1} << 18) ? threads : 1);
    packed.Pack(spec, weight);
    DirectConv(spec, packed, bias, epilogue, padded, y, threads);
    return;
  }
  const ConvGeometry g = GeometryOf(spec);
  const int batch = x.batch();
  y->Resize(batch, spec.output);
  const Chunking chunking(batch, g.out_pixels());
  const int64_t y_channel = y->per_channel();
  ParallelFor(chunking.chunks, threads, [&](int64_t chunk) {
    const int n0 = chunking.begin(chunk);
    const int n1 = chunking.end(chunk, batch);
    const int64_t cols = (n1 - n0) * g.out_pixels();
    float* col = ThreadScratch(0, g.patch() * cols).data();
    Im2Col(g, x, n0, n1, col);
    float* out = y->data() + n0 * g.out_pixels();
    // out [cout, cols] = w [cout, patch] * col [patch, cols]
    kernels.gemm({g.cout, static_cast<int>(cols), static_cast<int>(g.patch()), weight, g.patch(), false, col, cols,
                  false, out, y_channel});
    if (bias == nullptr && epilogue.scale == nullptr && epilogue.shift == nullptr && !epilogue.relu) {
      return;
    }
    for (int co = 0; co < g.cout; ++co) {
      float* row = out + co * y_channel;
      const float scale = epilogue.scale ? epilogue.scale[co] : 1.0f;
      const float shift = (epilogue.shift ? epilogue.shift[co] : 0.0f) + (bias ? bias[co] * scale : 0.0f);
      if (epilogue.relu) {
        for (int64_t i = 0; i < cols; ++i) {
          const float v = row[i] * scale + shift;
          row[i] = v < 0.0f ? 0.0f : v;  // NaN stays NaN, as ONNX defines Relu
        }
      } else {
        for (int64_t i = 0; i < cols; ++i) row[i] = row[i] * scale + shift;
      }
    }
  });
}

Conv2d::Conv2d(const LayerSpec& spec, LayerParameters* params) : Layer(spec, params) {
  assert(spec.kind == LayerKind::kConv2d && params != nullptr);
}

void Conv2d::Forward(const BatchActivation& x, BatchActivation* y, const LayerContext& ctx) {
  ConvForward(spec_, params_->weight.data(), spec_.has_bias ? params_->bias.data() : nullptr, x, y,
              ctx.threads);
}

void Conv2d::Backward(const BatchActivation& x, const BatchActivation& dy, BatchActivation* dx,
                      const LayerContext& ctx) {
  const ConvGeometry g = GeometryOf(spec_);
  const int batch = dy.batch();
  const Chunking chunking(batch, g.out_pixels(), 512, 4);
  const int64_t dy_channel = dy.per_channel();
  const KernelTable& kernels = Kernels();
  const bool direct_weight_grad = needs_.weight_grad && UsesDirectWeightGradient(kernels, g);
  const bool direct_input_grad = needs_.input_grad && dx != nullptr && UsesDirectInputGradient(kernels, g);
  // What is left for im2col + GEMM (and col2im) below.
  const bool weight_grad = needs_.weight_grad && !direct_weight_grad;
  const bool input_grad = needs_.input_grad && dx != nullptr && !direct_input_grad;
  assert((!needs_.weight_grad || x.batch() == batch) && "weight gradient needs the forward input");
  if (direct_weight_grad || direct_input_grad) {
    thread_local PixelMajorActivation dy_pm;
    ToPixelMajor(dy, direct_input_grad ? TransposedPadding(g) : 0, &dy_pm, ctx.threads);
    if (direct_weight_grad) {
      weight_grad_.Resize(params_->weight.shape());
      DirectWeightGradient(g, chunking, x, dy_pm, ctx.threads, weight_grad_.data());
    }
    if (direct_input_grad) DirectInputGradient(spec_, params_->weight.data(), dy_pm, dx, ctx.threads);
  }
  if (input_grad) {
    dx->Resize(batch, spec_.input);
    dx->SetZero();
  }
  // Partial weight gradients per chunk, summed in chunk order below (determinism).
  const int64_t weight_size = g.cout * g.patch();
  // (Reused across calls: the GEMMs overwrite every value, so no zeroing.)
  thread_local Tensor::Storage partial_buffer;
  if (weight_grad && static_cast<int64_t>(partial_buffer.size()) < chunking.chunks * weight_size) {
    partial_buffer.resize(chunking.chunks * weight_size);
  }
  float* const partial = partial_buffer.data();
  const float* w = params_->weight.data();
  ParallelFor(weight_grad || input_grad ? chunking.chunks : 0, ctx.threads, [&](int64_t chunk) {
    const int n0 = chunking.begin(chunk);
    const int n1 = chunking.end(chunk, batch);
    const int cols = static_cast<int>((n1 - n0) * g.out_pixels());
    const int patch = static_cast<int>(g.patch());
    const float* dout = dy.data() + n0 * g.out_pixels();  // [cout, cols], rows dy_channel apart
    if (weight_grad) {
      float* col = ThreadScratch(0, g.patch() * cols).data();
      Im2Col(g, x, n0, n1, col);
      // partial [cout, patch] = dout [cout, cols] * col [patch, cols]^T
      kernels.gemm({g.cout, patch, cols, dout, dy_channel, false, col, cols, true,
                    partial + chunk * weight_size, patch});
    }
    if (input_grad) {
      float* dcol = ThreadScratch(1, g.patch() * cols).data();
      // dcol [patch, cols] = w [cout, patch]^T * dout [cout, cols]
      kernels.gemm({patch, cols, g.cout, w, patch, true, dout, dy_channel, false, dcol, cols});
      Col2ImAdd(g, dcol, n0, n1, dx);
    }
  });
  if (weight_grad) {
    weight_grad_.Resize(params_->weight.shape());
    std::copy(partial, partial + weight_size, weight_grad_.data());
    for (int64_t c = 1; c < chunking.chunks; ++c) {
      kernels.add(partial + c * weight_size, weight_size, weight_grad_.data());
    }
  }
  if (needs_.bias_grad && spec_.has_bias) {
    bias_grad_.Resize(params_->bias.shape());
    for (int co = 0; co < g.cout; ++co) {
      bias_grad_[co] = static_cast<float>(Sum(dy.channel(co), dy_channel));
    }
  }
}

}  // namespace nanotune::nn
