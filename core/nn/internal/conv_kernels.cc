#include "core/nn/internal/conv_kernels.h"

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

#include "core/nn/internal/parallel.h"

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
// Max(a, b) = a > b ? a : b. (The maskz form: GCC 12 warns about the undefined
// source operand of plain _mm512_max_ps.)
inline Vec Max(Vec a, Vec b) { return _mm512_maskz_max_ps(0xffff, a, b); }
inline Vec ClampAtZero(Vec a) { return Max(a, _mm512_setzero_ps()); }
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
inline Vec Max(Vec a, Vec b) {
  for (int i = 0; i < 16; ++i) a.lane[i] = a.lane[i] > b.lane[i] ? a.lane[i] : b.lane[i];
  return a;
}
inline Vec ClampAtZero(Vec a) {
  for (float& x : a.lane) x = std::max(0.0f, x);
  return a;
}
inline void Store(float* p, Vec v, int lanes) {
  if (lanes > 0) std::memcpy(p, v.lane, std::min(lanes, 16) * sizeof(float));
}
#endif

// dst[j * dst_stride + i] = src[i * src_stride + j] for i < rows, j < cols: the
// copy between pixel-major and channel-major layouts. AVX-512 moves 16 x 16 blocks
// through registers (partial blocks with masked loads and stores).
void Transpose(const float* src, int64_t src_stride, int rows, int cols, float* dst, int64_t dst_stride) {
#if defined(__AVX512F__)
  if (rows == 1 || cols == 1) {  // a strided copy (one channel, or one pixel)
    for (int i = 0; i < rows; ++i) {
      for (int j = 0; j < cols; ++j) dst[j * dst_stride + i] = src[i * src_stride + j];
    }
    return;
  }
  for (int i0 = 0; i0 < rows; i0 += 16) {
    const int block_rows = std::min(16, rows - i0);
    const __mmask16 row_mask = static_cast<__mmask16>((1u << block_rows) - 1);
    for (int j0 = 0; j0 < cols; j0 += 16) {
      const int block_cols = std::min(16, cols - j0);
      const __mmask16 col_mask = static_cast<__mmask16>((1u << block_cols) - 1);
      __m512 r[16], t[16];
      for (int i = 0; i < 16; ++i) {
        r[i] = i < block_rows ? _mm512_maskz_loadu_ps(col_mask, src + (i0 + i) * src_stride + j0)
                              : _mm512_setzero_ps();
      }
      // Interleave pairs of rows, then quadruples, then 128- and 256-bit lanes.
      for (int i = 0; i < 8; ++i) {
        t[2 * i] = _mm512_unpacklo_ps(r[2 * i], r[2 * i + 1]);
        t[2 * i + 1] = _mm512_unpackhi_ps(r[2 * i], r[2 * i + 1]);
      }
      for (int i = 0; i < 4; ++i) {
        r[4 * i] = _mm512_shuffle_ps(t[4 * i], t[4 * i + 2], _MM_SHUFFLE(1, 0, 1, 0));
        r[4 * i + 1] = _mm512_shuffle_ps(t[4 * i], t[4 * i + 2], _MM_SHUFFLE(3, 2, 3, 2));
        r[4 * i + 2] = _mm512_shuffle_ps(t[4 * i + 1], t[4 * i + 3], _MM_SHUFFLE(1, 0, 1, 0));
        r[4 * i + 3] = _mm512_shuffle_ps(t[4 * i + 1], t[4 * i + 3], _MM_SHUFFLE(3, 2, 3, 2));
      }
      for (int i = 0; i < 2; ++i) {
        for (int j = 0; j < 4; ++j) {
          t[8 * i + j] = _mm512_shuffle_f32x4(r[8 * i + j], r[8 * i + j + 4], 0x88);
          t[8 * i + j + 4] = _mm512_shuffle_f32x4(r[8 * i + j], r[8 * i + j + 4], 0xdd);
        }
      }
      for (int j = 0; j < 8; ++j) {
        r[j] = _mm512_shuffle_f32x4(t[j], t[j + 8], 0x88);
        r[j + 8] = _mm512_shuffle_f32x4(t[j], t[j + 8], 0xdd);
      }
      for (int j = 0; j < block_cols; ++j) _mm512_mask_storeu_ps(dst + (j0 + j) * dst_stride + i0, row_mask, r[j]);
    }
  }
#else
  for (int i = 0; i < rows; ++i) {
    for (int j = 0; j < cols; ++j) dst[j * dst_stride + i] = src[i * src_stride + j];
  }
#endif
}

// ---------------------------------------------------------------------------
// The tile kernel.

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

// acc[r][b] += w[b] * in[r][j] for the 16 * B output channels of one tap j.
template <int B, int R>
inline void AccumulateTap(const float* const* in, int64_t j, const float* w, Vec (&acc)[R][B]) {
  Vec weight[B];
#pragma GCC unroll 4
  for (int b = 0; b < B; ++b) weight[b] = Load(w + 16 * b);
#pragma GCC unroll 16
  for (int r = 0; r < R; ++r) {
    const Vec x = Broadcast(in[r] + j);
#pragma GCC unroll 4
    for (int b = 0; b < B; ++b) acc[r][b] = MulAdd(weight[b], x, acc[r][b]);
  }
}

// One tile: R pixels x 16 * B output channels, summed over the taps (kh, kw, ci) in
// that order (for one kh the taps (kw, ci) of a pixel are contiguous inputs), then
// scaled, shifted and clamped. With G > 1 every G consecutive pixels are one
// max-pool window and only their maximum is stored, to out[r / G].
template <int B, int R, int G>
void ConvTile(const TileArgs& a) {
  static_assert(R % G == 0);
  Vec acc[R][B];
#pragma GCC unroll 16
  for (int r = 0; r < R; ++r) {
#pragma GCC unroll 4
    for (int b = 0; b < B; ++b) acc[r][b] = Zero();
  }
  const float* in[R];
#pragma GCC unroll 16
  for (int r = 0; r < R; ++r) in[r] = a.in[r];
  const float* w = a.weights;
  for (int kh = 0; kh < a.kernel; ++kh) {
    const int64_t begin = kh * a.row_stride, end = begin + a.row_taps;
    int64_t j = begin;
    for (; j + 2 <= end; j += 2, w += 32 * B) {  // two taps per trip: fewer loop overheads
      AccumulateTap(in, j, w, acc);
      AccumulateTap(in, j + 1, w + 16 * B, acc);
    }
    if (j < end) {
      AccumulateTap(in, j, w, acc);
      w += 16 * B;
    }
  }
  const int out_channels = a.out_channels;
  const bool relu = a.relu;
#pragma GCC unroll 4
  for (int b = 0; b < B; ++b) {
    const Vec scale = Load(a.scale + 16 * b);
    const Vec shift = Load(a.shift + 16 * b);
#pragma GCC unroll 16
    for (int u = 0; u < R / G; ++u) {
      Vec best = MulAdd(acc[u * G][b], scale, shift);
      if (relu) best = ClampAtZero(best);
#pragma GCC unroll 16
      for (int g = 1; g < G; ++g) {
        Vec v = MulAdd(acc[u * G + g][b], scale, shift);
        if (relu) v = ClampAtZero(v);
        best = Max(v, best);  // v > best ? v : best, as MaxPool2d
      }
      Store(a.out[u] + 16 * b, best, out_channels - 16 * b);
    }
  }
}

using TileKernel = void (*)(const TileArgs&);

// kernels[u - 1]: the tile kernel for u output units (pixels, or pool windows of G pixels).
template <int B, int G, size_t... U>
constexpr std::array<TileKernel, sizeof...(U)> TileKernels(std::index_sequence<U...>) {
  return {&ConvTile<B, G * (static_cast<int>(U) + 1), G>...};
}

// Output units per tile for B vector blocks and pool windows of G pixels: the
// tile's accumulators, B weight vectors and one broadcast input must fit in the
// 32 vector registers.
constexpr int MaxTileUnits(int blocks, int window_pixels) {
  return (blocks == 1 ? 16 : blocks == 2 ? 12 : 6) / window_pixels;
}
constexpr int kMaxTilePixels = 16;
constexpr int kMaxBlocks = 4;

TileKernel TileKernelFor(int blocks, int window_pixels, int units) {
  static constexpr auto k1 = TileKernels<1, 1>(std::make_index_sequence<MaxTileUnits(1, 1)>());
  static constexpr auto k2 = TileKernels<2, 1>(std::make_index_sequence<MaxTileUnits(2, 1)>());
  static constexpr auto k4 = TileKernels<4, 1>(std::make_index_sequence<MaxTileUnits(4, 1)>());
  static constexpr auto p1 = TileKernels<1, 4>(std::make_index_sequence<MaxTileUnits(1, 4)>());
  static constexpr auto p2 = TileKernels<2, 4>(std::make_index_sequence<MaxTileUnits(2, 4)>());
  static constexpr auto p4 = TileKernels<4, 4>(std::make_index_sequence<MaxTileUnits(4, 4)>());
  assert((window_pixels == 1 || window_pixels == 4) && units >= 1 &&
         units <= MaxTileUnits(blocks, window_pixels));
  const bool pooled = window_pixels == 4;
  switch (blocks) {
    case 1: return pooled ? p1[units - 1] : k1[units - 1];
    case 2: return pooled ? p2[units - 1] : k2[units - 1];
    default: return pooled ? p4[units - 1] : k4[units - 1];
  }
}

// Vector blocks per output-channel group: wide groups reuse each broadcast input
// more, but must not be mostly zero padding.
int BlocksFor(int cout) {
  if (cout <= 16) return 1;
  if (cout % 64 == 0) return 4;
  return 2;
}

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

  // Per-channel epilogue y = scale * conv + shift, with the bias folded into shift.
  // The buffers are reused across calls (Predict runs at batch 1 in about 0.2 ms);
  // the workers below see them through these pointers, not as their own thread_locals.
  thread_local std::vector<float> scale_buffer, shift_buffer;
  scale_buffer.assign(int64_t{weights.groups()} * group_channels, 1.0f);
  shift_buffer.assign(scale_buffer.size(), 0.0f);
  float* const scale = scale_buffer.data();
  float* const shift = shift_buffer.data();
  for (int co = 0; co < cout; ++co) {
    scale[co] = epilogue.scale ? epilogue.scale[co] : 1.0f;
    shift[co] = (epilogue.shift ? epilogue.shift[co] : 0.0f) + (bias ? bias[co] * scale[co] : 0.0f);
  }

  // Balanced tiles: as few as the register budget allows, of (nearly) equal size.
  const int max_units = MaxTileUnits(blocks, window_pixels);
  const int64_t min_tiles = (total + max_units - 1) / max_units;
  const int tile_units = static_cast<int>((total + min_tiles - 1) / min_tiles);
  const int64_t tiles = (total + tile_units - 1) / tile_units;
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
      const TileKernel kernel = TileKernelFor(blocks, window_pixels, units);
      for (int g = 0; g < weights.groups(); ++g) {
        const int c0 = g * group_channels;
        const int valid = std::min(group_channels, cout - c0);
        kernel({in, out, weights.group(g), scale + c0, shift + c0, x.row_stride(), k,
                k * spec.input.c, valid, epilogue.relu});
        if (pm) {
          for (int u = 0; u < units; ++u) out[u] += group_channels;
        } else {
          // Channel-major: pixel `first + u` of channel c is at channel(c)[first + u].
          Transpose(tile, group_channels, units, valid, cm->channel(c0) + first, cm->per_channel());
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

void ToPixelMajor(const BatchActivation& x, int pad, PixelMajorActivation* out, int threads) {
  const FeatureShape f = x.shape();
  out->Resize(x.batch(), f, pad);
  ParallelFor(x.batch(), threads, [&](int64_t n) {
    for (int h = 0; h < f.h; ++h) {
      Transpose(x.channel(0) + n * x.pixels() + int64_t{h} * f.w, x.per_channel(), f.c, f.w,
                out->at(static_cast<int>(n), h, 0), f.c);
    }
  });
}

void ToChannelMajor(const PixelMajorActivation& x, BatchActivation* out) {
  const FeatureShape f = x.shape();
  out->Resize(x.batch(), f);
  for (int n = 0; n < x.batch(); ++n) {
    for (int h = 0; h < f.h; ++h) {
      Transpose(x.at(n, h, 0), f.c, f.w, f.c, out->channel(0) + n * out->pixels() + int64_t{h} * f.w,
                out->per_channel());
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
  // Written in storage order (the reads stride over output channels instead).
  const int taps = k * k;
  float* dst = data_.data();
  for (int g = 0; g < groups_; ++g) {
    for (int t = 0; t < taps; ++t) {
      for (int ci = 0; ci < cin; ++ci) {
        for (int j = 0; j < channels; ++j) {
          const int co = g * channels + j;
          *dst++ = co < cout ? weight[(int64_t{co} * cin + ci) * taps + t] : 0.0f;
        }
      }
    }
  }
}

bool CanFuseMaxPool(const LayerSpec& pool) {
  return pool.kind == LayerKind::kMaxPool2d && pool.kernel == 2 && pool.stride == 2;
}

void DirectConv(const LayerSpec& spec, const PackedConvWeights& weights, const float* bias,
                const ConvEpilogue& epilogue, const PixelMajorActivation& x, int out_pad,
                PixelMajorActivation* y, int threads, const LayerSpec* pool) {
  assert(pool == nullptr || (CanFuseMaxPool(*pool) && pool->input == spec.output));
  y->Resize(x.batch(), pool ? pool->output : spec.output, out_pad);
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
