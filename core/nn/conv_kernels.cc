#include "core/nn/conv_kernels.h"

#include <algorithm>
#include <array>
#include <cassert>
#include <cstring>
#include <limits>
#include <utility>
#include <vector>

#if defined(__AVX512F__)
#include <immintrin.h>
#endif

#include "core/nn/parallel.h"

namespace nanotune::nn {
namespace {

// 16 float lanes: an AVX-512 register where the build has them, a plain array
// (which the compiler vectorises as it can) otherwise.
#if defined(__AVX512F__)
using Vec = __m512;
inline Vec Zero() { return _mm512_setzero_ps(); }
inline Vec Load(const float* p) { return _mm512_loadu_ps(p); }
inline Vec Broadcast(const float* p) { return _mm512_set1_ps(*p); }
inline Vec MulAdd(Vec a, Vec b, Vec c) { return _mm512_fmadd_ps(a, b, c); }
inline Vec ClampAtZero(Vec a) { return _mm512_max_ps(a, _mm512_setzero_ps()); }
// Stores the first `lanes` lanes (none when lanes <= 0).
inline void Store(float* p, Vec v, int lanes) {
  if (lanes >= 16) {
    _mm512_storeu_ps(p, v);
  } else if (lanes > 0) {
    _mm512_mask_storeu_ps(p, static_cast<__mmask16>((1u << lanes) - 1), v);
  }
}
#else
struct Vec {
  float lane[16];
};
inline Vec Zero() { return Vec{}; }
inline Vec Load(const float* p) {
  Vec v;
  std::memcpy(v.lane, p, sizeof v.lane);
  return v;
}
inline Vec Broadcast(const float* p) {
  Vec v;
  std::fill(v.lane, v.lane + 16, *p);
  return v;
}
inline Vec MulAdd(Vec a, Vec b, Vec c) {
  for (int i = 0; i < 16; ++i) c.lane[i] += a.lane[i] * b.lane[i];
  return c;
}
inline Vec ClampAtZero(Vec a) {
  for (float& x : a.lane) x = std::max(0.0f, x);
  return a;
}
inline void Store(float* p, Vec v, int lanes) {
  if (lanes > 0) std::memcpy(p, v.lane, std::min(lanes, 16) * sizeof(float));
}
#endif

// ---------------------------------------------------------------------------
// The tile kernel.

// Pixels per tile for B vector blocks of output channels: the R * B accumulators,
// B weight vectors and one broadcast input must fit in the 32 vector registers.
constexpr int MaxTilePixels(int blocks) { return blocks == 1 ? 16 : blocks == 2 ? 12 : 6; }
constexpr int kMaxTilePixels = 16;
constexpr int kMaxBlocks = 4;

struct TileArgs {
  const float* const* in;  // per pixel: its receptive field's top-left input, channel 0
  float* const* out;       // per pixel: where the group's output channels go
  const float* weights;    // the group's packed weights
  const float* scale;      // the group's epilogue, one value per output channel
  const float* shift;
  const int64_t* taps;     // input offset of each (kh, kw, ci) from a pixel's `in`
  int tap_count;           // k * k * cin
  int out_channels;        // valid output channels of the group (<= 16 * B)
  bool relu;
};

// One tile: R pixels x 16 * B output channels, summed over the taps (kh, kw, ci) in order.
template <int B, int R>
void ConvTile(const TileArgs& a) {
  Vec acc[R][B];
#pragma GCC unroll 16
  for (int r = 0; r < R; ++r) {
#pragma GCC unroll 4
    for (int b = 0; b < B; ++b) acc[r][b] = Zero();
  }
  const float* w = a.weights;
  for (int t = 0; t < a.tap_count; ++t, w += 16 * B) {
    const int64_t offset = a.taps[t];
    Vec weight[B];
#pragma GCC unroll 4
    for (int b = 0; b < B; ++b) weight[b] = Load(w + 16 * b);
#pragma GCC unroll 16
    for (int r = 0; r < R; ++r) {
      const Vec x = Broadcast(a.in[r] + offset);
#pragma GCC unroll 4
      for (int b = 0; b < B; ++b) acc[r][b] = MulAdd(weight[b], x, acc[r][b]);
    }
  }
#pragma GCC unroll 4
  for (int b = 0; b < B; ++b) {
    const Vec scale = Load(a.scale + 16 * b);
    const Vec shift = Load(a.shift + 16 * b);
#pragma GCC unroll 16
    for (int r = 0; r < R; ++r) {
      Vec v = MulAdd(acc[r][b], scale, shift);
      if (a.relu) v = ClampAtZero(v);
      Store(a.out[r] + 16 * b, v, a.out_channels - 16 * b);
    }
  }
}

using TileKernel = void (*)(const TileArgs&);

template <int B, size_t... R>
constexpr std::array<TileKernel, sizeof...(R)> TileKernels(std::index_sequence<R...>) {
  return {&ConvTile<B, static_cast<int>(R) + 1>...};
}

TileKernel TileKernelFor(int blocks, int pixels) {
  static constexpr auto k1 = TileKernels<1>(std::make_index_sequence<MaxTilePixels(1)>());
  static constexpr auto k2 = TileKernels<2>(std::make_index_sequence<MaxTilePixels(2)>());
  static constexpr auto k4 = TileKernels<4>(std::make_index_sequence<MaxTilePixels(4)>());
  assert(pixels >= 1 && pixels <= MaxTilePixels(blocks));
  switch (blocks) {
    case 1: return k1[pixels - 1];
    case 2: return k2[pixels - 1];
    default: return k4[pixels - 1];
  }
}

// Vector blocks per output-channel group: wide groups reuse each broadcast input
// more, but must not be mostly zero padding.
int BlocksFor(int cout) {
  if (cout <= 16) return 1;
  if (cout % 64 == 0) return 4;
  return 2;
}

// Walks output pixels in raster order (sample, row, column), tracking where each
// one's receptive field starts in the input and where its output goes.
class PixelWalker {
 public:
  PixelWalker(const LayerSpec& spec, const PixelMajorActivation& x, PixelMajorActivation* y)
      : hout_(spec.output.h),
        wout_(spec.output.w),
        in_origin_(x.at(0, -spec.padding, -spec.padding)),
        in_sample_(x.sample_stride()),
        in_row_(spec.stride * x.row_stride()),
        in_column_(spec.stride * x.pixel_stride()),
        out_origin_(y ? y->at(0, 0, 0) : nullptr),
        out_sample_(y ? y->sample_stride() : 0),
        out_row_(y ? y->row_stride() : 0),
        out_column_(y ? y->pixel_stride() : 0) {}

  void Seek(int64_t pixel) {
    const int64_t per_sample = int64_t{hout_} * wout_;
    n_ = static_cast<int>(pixel / per_sample);
    oh_ = static_cast<int>(pixel % per_sample / wout_);
    ow_ = static_cast<int>(pixel % wout_);
    StartRow();
    in_ += ow_ * in_column_;
    out_ += ow_ * out_column_;
  }
  void Next() {
    in_ += in_column_;
    out_ += out_column_;
    if (++ow_ < wout_) return;
    ow_ = 0;
    if (++oh_ == hout_) {
      oh_ = 0;
      ++n_;
    }
    StartRow();
  }
  const float* in() const { return in_; }
  float* out() const { return out_; }  // null for channel-major output

 private:
  void StartRow() {
    in_ = in_origin_ + n_ * in_sample_ + oh_ * in_row_;
    out_ = out_origin_ ? out_origin_ + n_ * out_sample_ + oh_ * out_row_ : nullptr;
  }
  int hout_, wout_;
  const float* in_origin_;
  int64_t in_sample_, in_row_, in_column_;
  float* out_origin_;
  int64_t out_sample_, out_row_, out_column_;
  int n_ = 0, oh_ = 0, ow_ = 0;
  const float* in_ = nullptr;
  float* out_ = nullptr;
};

// Runs conv `spec` on x, writing either pixel-major (pm) or channel-major (cm) output.
void RunDirectConv(const LayerSpec& spec, const PackedConvWeights& weights, const float* bias,
                   const ConvEpilogue& epilogue, const PixelMajorActivation& x,
                   PixelMajorActivation* pm, BatchActivation* cm, int threads) {
  assert(x.shape() == spec.input && x.pad() >= spec.padding && !weights.empty());
  const int hout = spec.output.h, wout = spec.output.w, cout = spec.output.c;
  const int k = spec.kernel;
  const int64_t total = x.batch() * int64_t{hout} * wout;
  const int group_channels = weights.group_channels();
  const int blocks = weights.blocks();

  // Per-channel epilogue y = scale * conv + shift, with the bias folded into shift.
  std::vector<float> scale(int64_t{weights.groups()} * group_channels, 1.0f);
  std::vector<float> shift(scale.size(), 0.0f);
  for (int co = 0; co < cout; ++co) {
    scale[co] = epilogue.scale ? epilogue.scale[co] : 1.0f;
    shift[co] = (epilogue.shift ? epilogue.shift[co] : 0.0f) + (bias ? bias[co] * scale[co] : 0.0f);
  }

  // Balanced tiles: as few as the register budget allows, of (nearly) equal size.
  const int max_pixels = MaxTilePixels(blocks);
  const int64_t min_tiles = (total + max_pixels - 1) / max_pixels;
  const int tile_pixels = static_cast<int>((total + min_tiles - 1) / min_tiles);
  const int64_t tiles = (total + tile_pixels - 1) / tile_pixels;
  // Tasks of a fixed number of tiles (about 256k multiply-adds), whatever the thread count.
  const int64_t tile_macs = int64_t{tile_pixels} * k * k * spec.input.c * cout;
  const int64_t tiles_per_task = std::max<int64_t>(1, (int64_t{1} << 18) / std::max<int64_t>(1, tile_macs));
  const int64_t tasks = (tiles + tiles_per_task - 1) / tiles_per_task;

  // Input offset of every tap (kh, kw, ci) from a pixel's receptive-field origin.
  std::vector<int64_t> taps;
  taps.reserve(int64_t{k} * k * spec.input.c);
  for (int kh = 0; kh < k; ++kh) {
    for (int kw = 0; kw < k; ++kw) {
      for (int ci = 0; ci < spec.input.c; ++ci) taps.push_back(kh * x.row_stride() + kw * x.pixel_stride() + ci);
    }
  }

  ParallelFor(tasks, threads, [&](int64_t task) {
    alignas(64) float tile[kMaxTilePixels * 16 * kMaxBlocks];
    const float* in[kMaxTilePixels];
    float* out[kMaxTilePixels];
    const int64_t tile_begin = task * tiles_per_task;
    const int64_t tile_end = std::min(tiles, tile_begin + tiles_per_task);
    PixelWalker walker(spec, x, pm);
    walker.Seek(tile_begin * tile_pixels);
    for (int64_t t = tile_begin; t < tile_end; ++t) {
      const int64_t first = t * tile_pixels;
      const int pixels = static_cast<int>(std::min<int64_t>(tile_pixels, total - first));
      for (int r = 0; r < pixels; ++r, walker.Next()) {
        in[r] = walker.in();
        out[r] = pm ? walker.out() : tile + r * group_channels;
      }
      const TileKernel kernel = TileKernelFor(blocks, pixels);
      for (int g = 0; g < weights.groups(); ++g) {
        const int c0 = g * group_channels;
        const int valid = std::min(group_channels, cout - c0);
        kernel({in, out, weights.group(g), scale.data() + c0, shift.data() + c0, taps.data(),
                static_cast<int>(taps.size()), valid, epilogue.relu});
        if (pm) {
          for (int r = 0; r < pixels; ++r) out[r] += group_channels;
        } else {
          // Channel-major: pixel `first + r` of channel c is at channel(c)[first + r].
          for (int c = 0; c < valid; ++c) {
            float* row = cm->channel(c0 + c) + first;
            for (int r = 0; r < pixels; ++r) row[r] = tile[r * group_channels + c];
          }
        }
      }
    }
  });
}

}  // namespace

// ---------------------------------------------------------------------------
// Layouts.

void PixelMajorActivation::Resize(int batch, FeatureShape shape, int pad) {
  assert(batch >= 0 && pad >= 0);
  batch_ = batch;
  shape_ = shape;
  pad_ = pad;
  data_.resize(batch * sample_stride());
  if (pad == 0) return;
  const int64_t row = row_stride();
  const int64_t border = pad * pixel_stride();
  for (int n = 0; n < batch; ++n) {
    float* sample = data_.data() + n * sample_stride();
    std::fill(sample, sample + pad * row, 0.0f);
    for (int h = 0; h < shape.h; ++h) {
      float* line = sample + (h + pad) * row;
      std::fill(line, line + border, 0.0f);
      std::fill(line + row - border, line + row, 0.0f);
    }
    std::fill(sample + (shape.h + pad) * row, sample + sample_stride(), 0.0f);
  }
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

void ToPixelMajor(const BatchActivation& x, int pad, PixelMajorActivation* out) {
  const FeatureShape f = x.shape();
  out->Resize(x.batch(), f, pad);
  for (int n = 0; n < x.batch(); ++n) {
    for (int h = 0; h < f.h; ++h) {
      float* dst = out->at(n, h, 0);
      for (int c = 0; c < f.c; ++c) {
        const float* src = x.channel(c) + n * x.pixels() + int64_t{h} * f.w;
        for (int w = 0; w < f.w; ++w) dst[int64_t{w} * f.c + c] = src[w];
      }
    }
  }
}

void ToChannelMajor(const PixelMajorActivation& x, BatchActivation* out) {
  const FeatureShape f = x.shape();
  out->Resize(x.batch(), f);
  for (int n = 0; n < x.batch(); ++n) {
    for (int h = 0; h < f.h; ++h) {
      const float* src = x.at(n, h, 0);
      for (int c = 0; c < f.c; ++c) {
        float* dst = out->channel(c) + n * out->pixels() + int64_t{h} * f.w;
        for (int w = 0; w < f.w; ++w) dst[w] = src[int64_t{w} * f.c + c];
      }
    }
  }
}

void PackedConvWeights::Pack(const LayerSpec& spec, const float* weight) {
  assert(spec.kind == LayerKind::kConv2d);
  const int cout = spec.output.c, cin = spec.input.c, k = spec.kernel;
  blocks_ = BlocksFor(cout);
  const int channels = group_channels();
  groups_ = (cout + channels - 1) / channels;
  group_size_ = int64_t{k} * k * cin * channels;
  data_.resize(groups_ * group_size_);
  std::fill(data_.begin(), data_.end(), 0.0f);
  for (int co = 0; co < cout; ++co) {
    float* group = data_.data() + (co / channels) * group_size_ + co % channels;
    for (int ci = 0; ci < cin; ++ci) {
      for (int kh = 0; kh < k; ++kh) {
        for (int kw = 0; kw < k; ++kw) {
          group[((int64_t{kh} * k + kw) * cin + ci) * channels] = *weight++;
        }
      }
    }
  }
}

void DirectConv(const LayerSpec& spec, const PackedConvWeights& weights, const float* bias,
                const ConvEpilogue& epilogue, const PixelMajorActivation& x, int out_pad,
                PixelMajorActivation* y, int threads) {
  y->Resize(x.batch(), spec.output, out_pad);
  RunDirectConv(spec, weights, bias, epilogue, x, y, nullptr, threads);
}

void DirectConv(const LayerSpec& spec, const PackedConvWeights& weights, const float* bias,
                const ConvEpilogue& epilogue, const PixelMajorActivation& x, BatchActivation* y,
                int threads) {
  y->Resize(x.batch(), spec.output);
  RunDirectConv(spec, weights, bias, epilogue, x, nullptr, y, threads);
}

void MaxPoolPixelMajor(const LayerSpec& spec, const PixelMajorActivation& x, int out_pad,
                       PixelMajorActivation* y, int threads) {
  assert(spec.kind == LayerKind::kMaxPool2d && x.shape() == spec.input);
  const int k = spec.kernel, s = spec.stride;
  const FeatureShape out = spec.output;
  const int channels = out.c;
  y->Resize(x.batch(), out, out_pad);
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
