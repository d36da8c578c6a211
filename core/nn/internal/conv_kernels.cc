#include "core/nn/internal/conv_kernels.h"

#include <algorithm>
#include <cassert>
#include <cstring>
#include <limits>
#include <utility>
#include <vector>

#include "core/nn/internal/kernel_table.h"
#include "core/nn/internal/parallel.h"

namespace nanotune::nn {
namespace {

constexpr int kMaxBlocks = 4;

// Walks the output units in raster order (sample, row, column): conv output pixels,
// or with window 2 the 2x2 max-pool windows over them. Tracks where each unit's
// pixels read the input (their receptive fields' top-left corners) and where the
// unit's output goes.
class UnitWalker {
 public:
  UnitWalker(const LayerSpec& spec, int window, const PixelMajorActivation& x,
             PixelMajorActivation* y)
      : window_(window),
        hunits_(spec.output.h / window),
        wunits_(spec.output.w / window),
        in_origin_(x.at(0, -spec.padding, -spec.padding)),
        in_sample_(x.sample_stride()),
        in_row_(spec.stride * x.row_stride()),
        in_column_(spec.stride * x.pixel_stride()),
        out_origin_(y ? y->at(0, 0, 0) : nullptr),
        out_sample_(y ? y->sample_stride() : 0),
        out_row_(y ? y->row_stride() : 0),
        out_column_(y ? y->pixel_stride() : 0) {}

  void Seek(int64_t unit) {
    const int64_t per_sample = int64_t{hunits_} * wunits_;
    n_ = static_cast<int>(unit / per_sample);
    uh_ = static_cast<int>(unit % per_sample / wunits_);
    uw_ = static_cast<int>(unit % wunits_);
    StartRow();
    in_ += uw_ * window_ * in_column_;
    out_ += uw_ * out_column_;
  }
  void Next() {
    in_ += window_ * in_column_;
    out_ += out_column_;
    if (++uw_ < wunits_) return;
    uw_ = 0;
    if (++uh_ == hunits_) {
      uh_ = 0;
      ++n_;
    }
    StartRow();
  }
  // Input of the unit's pixel (dy, dx) of its window.
  const float* in(int dy = 0, int dx = 0) const { return in_ + dy * in_row_ + dx * in_column_; }
  float* out() const { return out_; }  // null for channel-major output

 private:
  void StartRow() {
    in_ = in_origin_ + n_ * in_sample_ + uh_ * window_ * in_row_;
    out_ = out_origin_ ? out_origin_ + n_ * out_sample_ + uh_ * out_row_ : nullptr;
  }
  int window_, hunits_, wunits_;
  const float* in_origin_;
  int64_t in_sample_, in_row_, in_column_;
  float* out_origin_;
  int64_t out_sample_, out_row_, out_column_;
  int n_ = 0, uh_ = 0, uw_ = 0;
  const float* in_ = nullptr;
  float* out_ = nullptr;
};

// Runs conv `spec` on x, writing either pixel-major (pm, optionally max-pooled over
// `window` x `window`, window 1 or 2) or channel-major (cm) output.
void RunDirectConv(const LayerSpec& spec, const PackedConvWeights& weights, const float* bias,
                   const ConvEpilogue& epilogue, const PixelMajorActivation& x, int window,
                   PixelMajorActivation* pm, BatchActivation* cm, int threads) {
  assert(x.shape() == spec.input && x.pad() >= spec.padding && !weights.empty());
  assert(window == 1 || (window == 2 && pm != nullptr));
  const int cout = spec.output.c, k = spec.kernel;
  const int window_pixels = window * window;
  const int64_t total = x.batch() * int64_t{spec.output.h / window} * (spec.output.w / window);
  const int group_channels = weights.group_channels();
  const int blocks = weights.blocks();
  const KernelTable& kernels = Kernels();

  // Per-channel epilogue y = scale * conv + shift, with the bias folded into shift.
  // The buffers are reused across calls (Predict runs at batch 1 in about 0.2 ms);
  // the workers below see them through these pointers, not as their own thread_locals.
  thread_local std::vector<float> scale_buffer, shift_buffer;
  scale_buffer.assign(int64_t{weights.groups()} * group_channels, 1.0f);
  shift_buffer.assign(scale_buffer.size(), 0.0f);
  float* const scale = scale_buffer.data();
  float* const shift = shift_buffer.data();
  FoldEpilogue(epilogue, bias, cout, scale, shift);

  const int max_units = kernels.max_tile_units(blocks, window_pixels);
  assert(max_units * window_pixels <= kMaxTilePixels && blocks <= kMaxBlocks);
  const TilePlan plan = BalancedTiles(total, max_units);
  const int tile_units = plan.tile_units;
  const int64_t tiles = plan.tiles;
  // Tasks of a fixed number of tiles (about 256k multiply-adds), whatever the thread
  // count. Channel-major output puts neighbouring tiles in the same cache lines of
  // every channel row, so there a task spans at least 128 pixels: threads then
  // share lines only at task boundaries.
  const int64_t tile_macs = int64_t{tile_units} * window_pixels * k * k * spec.input.c * cout;
  const int64_t min_tiles_per_task = cm ? (128 + tile_units - 1) / tile_units : 1;
  const int64_t tiles_per_task =
      std::max(min_tiles_per_task, (int64_t{1} << 18) / std::max<int64_t>(1, tile_macs));
  const int64_t tasks = (tiles + tiles_per_task - 1) / tiles_per_task;

  ParallelFor(tasks, threads, [&](int64_t task) {
    alignas(64) float tile[kMaxTilePixels * 16 * kMaxBlocks];
    const float* in[kMaxTilePixels];
    float* out[kMaxTilePixels];
    const int64_t tile_begin = task * tiles_per_task;
    const int64_t tile_end = std::min(tiles, tile_begin + tiles_per_task);
    UnitWalker walker(spec, window, x, pm);
    walker.Seek(tile_begin * tile_units);
    for (int64_t t = tile_begin; t < tile_end; ++t) {
      const int64_t first = t * tile_units;
      const int units = static_cast<int>(std::min<int64_t>(tile_units, total - first));
      for (int u = 0; u < units; ++u, walker.Next()) {
        if (window == 1) {
          in[u] = walker.in();
        } else {
          for (int p = 0; p < 4; ++p) in[4 * u + p] = walker.in(p / 2, p % 2);
        }
        out[u] = pm ? walker.out() : tile + u * group_channels;
      }
      const TileKernel kernel = kernels.tile_kernel(blocks, window_pixels, units);
      assert(kernel != nullptr);
      for (int g = 0; g < weights.groups(); ++g) {
        const int c0 = g * group_channels;
        const int valid = std::min(group_channels, cout - c0);
        kernel({in, out, weights.group(g), scale + c0, shift + c0, x.row_stride(), k,
                k * spec.input.c, valid, epilogue.relu});
        if (pm) {
          for (int u = 0; u < units; ++u) out[u] += group_channels;
        } else {
          // Channel-major: pixel `first + u` of channel c is at channel(c)[first + u].
          kernels.transpose(tile, group_channels, units, valid, cm->channel(c0) + first, cm->per_channel());
        }
      }
    }
  });
}

}  // namespace

// ---------------------------------------------------------------------------
// Layouts.

void FoldEpilogue(const ConvEpilogue& epilogue, const float* bias, int channels, float* scale, float* shift) {
  for (int c = 0; c < channels; ++c) {
    scale[c] = epilogue.scale ? epilogue.scale[c] : 1.0f;
    shift[c] = (epilogue.shift ? epilogue.shift[c] : 0.0f) + (bias ? bias[c] * scale[c] : 0.0f);
  }
}

void PixelMajorActivation::Resize(int batch, FeatureShape shape, int pad, int threads) {
  assert(batch >= 0 && pad >= 0);
  batch_ = batch;
  shape_ = shape;
  pad_ = pad;
  data_.resize(batch * sample_stride() + kReadSlack);
  if (pad == 0) return;
  const int64_t row = row_stride();
  const int64_t border = pad * pixel_stride();
  ParallelFor(batch, threads, [&](int64_t n) {
    float* sample = data_.data() + n * sample_stride();
    std::fill(sample, sample + pad * row, 0.0f);
    for (int h = 0; h < shape.h; ++h) {
      float* line = sample + (h + pad) * row;
      std::fill(line, line + border, 0.0f);
      std::fill(line + row - border, line + row, 0.0f);
    }
    std::fill(sample + (shape.h + pad) * row, sample + sample_stride(), 0.0f);
  });
}

void ToPixelMajor(const Tensor& nchw, int pad, PixelMajorActivation* out) {
  const Shape s = nchw.shape();
  out->Resize(s.n, {s.c, s.h, s.w}, pad);
  for (int n = 0; n < s.n; ++n) {
    for (int c = 0; c < s.c; ++c) {
      for (int h = 0; h < s.h; ++h) {
        const float* src = nchw.sample(n) + (int64_t{c} * s.h + h) * s.w;
        float* dst = out->at(n, h, 0) + c;
        if (s.c == 1) {
          std::memcpy(dst, src, s.w * sizeof(float));
        } else {
          for (int w = 0; w < s.w; ++w) dst[w * s.c] = src[w];
        }
      }
    }
  }
}

void ToPixelMajor(const BatchActivation& x, int pad, PixelMajorActivation* out, int threads) {
  const FeatureShape f = x.shape();
  out->Resize(x.batch(), f, pad, threads);
  const KernelTable& kernels = Kernels();
  ParallelFor(x.batch(), threads, [&](int64_t n) {
    for (int h = 0; h < f.h; ++h) {
      kernels.transpose(x.channel(0) + n * x.pixels() + int64_t{h} * f.w, x.per_channel(), f.c, f.w,
                out->at(static_cast<int>(n), h, 0), f.c);
    }
  });
}

void ToChannelMajor(const PixelMajorActivation& x, BatchActivation* out, int threads) {
  const FeatureShape f = x.shape();
  out->Resize(x.batch(), f);
  const KernelTable& kernels = Kernels();
  ParallelFor(x.batch(), threads, [&](int64_t n) {
    for (int h = 0; h < f.h; ++h) {
      kernels.transpose(x.at(static_cast<int>(n), h, 0), f.c, f.w, f.c,
                        out->channel(0) + n * out->pixels() + int64_t{h} * f.w, out->per_channel());
    }
  });
}

void PackedConvWeights::Pack(const LayerSpec& spec, const float* weight, int threads) {
  assert(spec.kind == LayerKind::kConv2d);
  Pack(spec.output.c, spec.input.c, spec.kernel, spec.kernel, weight, threads);
}

void PackedConvWeights::Pack(int cout, int cin, int kernel_h, int kernel_w, const float* weight, int threads) {
  const int taps = kernel_h * kernel_w;
  std::vector<int64_t> tap_offsets(taps);
  for (int t = 0; t < taps; ++t) tap_offsets[t] = t;
  Pack(cout, cin, taps, weight, int64_t{cin} * taps, taps, tap_offsets.data(), threads);
}

void PackedConvWeights::Pack(int cout, int cin, int taps, const float* weight, int64_t co_stride, int64_t ci_stride,
                             const int64_t* tap_offsets, int threads) {
  blocks_ = Kernels().blocks_for(cout);
  const int channels = group_channels();
  groups_ = (cout + channels - 1) / channels;
  group_size_ = int64_t{taps} * cin * channels;
  data_.resize(groups_ * group_size_);
  // Per (group, tap), written in storage order (the reads stride over output channels
  // instead). (A parallel region costs more than packing a small layer.)
  float* const packed = data_.data();
  const int64_t block = int64_t{cin} * channels;
  ParallelFor(int64_t{groups_} * taps, groups_ * group_size_ >= (int64_t{1} << 15) ? threads : 1, [&](int64_t task) {
    const int g = static_cast<int>(task / taps), t = static_cast<int>(task % taps);
    const float* const tap = weight + tap_offsets[t];
    float* dst = packed + task * block;
    for (int ci = 0; ci < cin; ++ci) {
      for (int j = 0; j < channels; ++j) {
        const int co = g * channels + j;
        *dst++ = co < cout ? tap[co * co_stride + ci * ci_stride] : 0.0f;
      }
    }
  });
}

TilePlan BalancedTiles(int64_t units, int max_units) {
  assert(units >= 0 && max_units > 0);
  if (units == 0) return {1, 0};
  const int64_t min_tiles = (units + max_units - 1) / max_units;
  const int tile_units = static_cast<int>((units + min_tiles - 1) / min_tiles);
  return {tile_units, (units + tile_units - 1) / tile_units};
}

bool CanFuseMaxPool(const LayerSpec& pool) {
  return pool.kind == LayerKind::kMaxPool2d && pool.kernel == 2 && pool.stride == 2;
}

void DirectConv(const LayerSpec& spec, const PackedConvWeights& weights, const float* bias,
                const ConvEpilogue& epilogue, const PixelMajorActivation& x, int out_pad,
                PixelMajorActivation* y, int threads, const LayerSpec* pool) {
  assert(pool == nullptr || (CanFuseMaxPool(*pool) && pool->input == spec.output));
  y->Resize(x.batch(), pool ? pool->output : spec.output, out_pad, threads);
  RunDirectConv(spec, weights, bias, epilogue, x, pool ? 2 : 1, y, nullptr, threads);
}

void DirectConv(const LayerSpec& spec, const PackedConvWeights& weights, const float* bias,
                const ConvEpilogue& epilogue, const PixelMajorActivation& x, BatchActivation* y,
                int threads) {
  y->Resize(x.batch(), spec.output);
  RunDirectConv(spec, weights, bias, epilogue, x, 1, nullptr, y, threads);
}

void MaxPoolPixelMajor(const LayerSpec& spec, const PixelMajorActivation& x, int out_pad,
                       PixelMajorActivation* y, int threads) {
  assert(spec.kind == LayerKind::kMaxPool2d && x.shape() == spec.input);
  const int k = spec.kernel, s = spec.stride;
  const FeatureShape out = spec.output;
  const int channels = out.c;
  y->Resize(x.batch(), out, out_pad, threads);
  ParallelFor(int64_t{x.batch()} * out.h, threads, [&](int64_t row) {
    const int n = static_cast<int>(row / out.h), oh = static_cast<int>(row % out.h);
    for (int ow = 0; ow < out.w; ++ow) {
      float* best = y->at(n, oh, ow);
      std::fill(best, best + channels, -std::numeric_limits<float>::infinity());
      for (int kh = 0; kh < k; ++kh) {
        for (int kw = 0; kw < k; ++kw) {
          const float* v = x.at(n, oh * s + kh, ow * s + kw);
          for (int c = 0; c < channels; ++c) best[c] = v[c] > best[c] ? v[c] : best[c];
        }
      }
    }
  });
}

}  // namespace nanotune::nn
