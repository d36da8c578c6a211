#pragma once
// The direct convolution's register tiles (conv_kernels.h), written once over a
// level's 16-lane vector operations and instantiated by each level's unit
// (kernels_<level>.cc) with its own Ops. Include only from those units: Ops lives in
// their anonymous namespace, so every instantiation here is local to its unit (see
// kernel_table.h on why that matters).
//
// Ops provides: a 16-lane type Vec; Zero(), Load(p), Broadcast(p), MulAdd(a, b, c)
// (a * b + c), Max(a, b) (a > b ? a : b, so b when either is NaN), ClampAtZero(a)
// (NaN stays NaN, as ONNX defines Relu), Store(p, v, lanes) (the first `lanes` lanes,
// none when lanes <= 0); and MaxTileUnits(blocks, window_pixels), the tile sizes the
// level's registers hold.

#include <array>
#include <cstddef>
#include <utility>

#include "core/nn/internal/kernel_table.h"

namespace nanotune::nn {

template <typename Ops>
struct ConvTiles {
  using Vec = typename Ops::Vec;

  // acc[r][b] += w[b] * in[r][j] for the 16 * B output channels of one tap j.
  template <int B, int R>
  static inline void AccumulateTap(const float* const* in, int64_t j, const float* w, Vec (&acc)[R][B]) {
    Vec weight[B];
#pragma GCC unroll 4
    for (int b = 0; b < B; ++b) weight[b] = Ops::Load(w + 16 * b);
#pragma GCC unroll 16
    for (int r = 0; r < R; ++r) {
      const Vec x = Ops::Broadcast(in[r] + j);
#pragma GCC unroll 4
      for (int b = 0; b < B; ++b) acc[r][b] = Ops::MulAdd(weight[b], x, acc[r][b]);
    }
  }

  // One tile: R pixels x 16 * B output channels, summed over the taps (kh, kw, ci) in
  // that order (for one kh the taps (kw, ci) of a pixel are contiguous inputs), then
  // scaled, shifted and clamped. With G > 1 every G consecutive pixels are one
  // max-pool window and only their maximum is stored, to out[r / G].
  template <int B, int R, int G>
  static void Tile(const TileArgs& a) {
    static_assert(R % G == 0);
    Vec acc[R][B];
#pragma GCC unroll 16
    for (int r = 0; r < R; ++r) {
#pragma GCC unroll 4
      for (int b = 0; b < B; ++b) acc[r][b] = Ops::Zero();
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
      const Vec scale = Ops::Load(a.scale + 16 * b);
      const Vec shift = Ops::Load(a.shift + 16 * b);
#pragma GCC unroll 16
      for (int u = 0; u < R / G; ++u) {
        Vec best = Ops::MulAdd(acc[u * G][b], scale, shift);
        if (relu) best = Ops::ClampAtZero(best);
#pragma GCC unroll 16
        for (int g = 1; g < G; ++g) {
          Vec v = Ops::MulAdd(acc[u * G + g][b], scale, shift);
          if (relu) v = Ops::ClampAtZero(v);
          best = Ops::Max(v, best);  // v > best ? v : best, as MaxPool2d
        }
        Ops::Store(a.out[u] + 16 * b, best, out_channels - 16 * b);
      }
    }
  }

  template <size_t N>
  struct KernelList {
    TileKernel kernel[N];
  };
  // list.kernel[u - 1]: the tile kernel for u output units of G pixels each.
  template <int B, int G, size_t... U>
  static constexpr KernelList<sizeof...(U)> List(std::index_sequence<U...>) {
    return {{&Tile<B, G * (static_cast<int>(U) + 1), G>...}};
  }
  template <int B, int G>
  static TileKernel Pick(int units) {
    constexpr int most = Ops::MaxTileUnits(B, G);
    static_assert(most >= 1);
    static constexpr KernelList<most> list = List<B, G>(std::make_index_sequence<most>());
    return units >= 1 && units <= most ? list.kernel[units - 1] : nullptr;
  }

  // The kernel for `blocks` (1, 2 or 4) vector blocks, windows of 1 or 4 pixels.
  static TileKernel For(int blocks, int window_pixels, int units) {
    const bool pooled = window_pixels == 4;
    switch (blocks) {
      case 1: return pooled ? Pick<1, 4>(units) : Pick<1, 1>(units);
      case 2: return pooled ? Pick<2, 4>(units) : Pick<2, 1>(units);
      default: return pooled ? Pick<4, 4>(units) : Pick<4, 1>(units);
    }
  }
  static int MaxUnits(int blocks, int window_pixels) { return Ops::MaxTileUnits(blocks, window_pixels); }
};

// The weight gradient's tiles (WeightGradTileArgs): R output channels x 16 * B taps of
// accumulators; per pixel, B vector loads of the input's taps and R broadcasts of the
// output gradient, R * B multiply-adds, each sum in pixel order.
template <typename Ops>
struct WeightGradTiles {
  using Vec = typename Ops::Vec;

  template <int B, int R>
  static void Tile(const WeightGradTileArgs& a) {
    Vec acc[R][B];
#pragma GCC unroll 16
    for (int r = 0; r < R; ++r) {
#pragma GCC unroll 4
      for (int b = 0; b < B; ++b) acc[r][b] = Ops::Zero();
    }
    for (int row = 0; row < a.rows; ++row) {
      const float* x = a.x + a.x_rows[row];
      const float* dy = a.dy + a.dy_rows[row];
      for (int p = 0; p < a.row_pixels; ++p, x += a.x_step, dy += a.dy_step) {
        Vec in[B];
#pragma GCC unroll 4
        for (int b = 0; b < B; ++b) in[b] = Ops::Load(x + 16 * b);
#pragma GCC unroll 16
        for (int r = 0; r < R; ++r) {
          const Vec g = Ops::Broadcast(dy + r);
#pragma GCC unroll 4
          for (int b = 0; b < B; ++b) acc[r][b] = Ops::MulAdd(in[b], g, acc[r][b]);
        }
      }
    }
    // (Unrolled with the test inside: a loop that stopped at a.channels made GCC keep
    // acc in memory at the AVX2 level, storing it on every pixel.)
#pragma GCC unroll 16
    for (int r = 0; r < R; ++r) {
      if (r >= a.channels) break;
#pragma GCC unroll 4
      for (int b = 0; b < B; ++b) Ops::Store(a.out + r * a.out_stride + 16 * b, acc[r][b], 16);
    }
  }
};

// The kernels Tiles::Tile<i, j> for 1 <= i <= Rows, 1 <= j <= Cols, as a table looked
// up at run time (null outside it).
template <typename Tiles, typename Kernel, int Rows, int Cols>
struct KernelGrid {
  template <int I, size_t... J>
  static constexpr std::array<Kernel, Cols> Row(std::index_sequence<J...>) {
    return {&Tiles::template Tile<I, static_cast<int>(J) + 1>...};
  }
  template <size_t... I>
  static constexpr std::array<std::array<Kernel, Cols>, Rows> Table(std::index_sequence<I...>) {
    return {Row<static_cast<int>(I) + 1>(std::make_index_sequence<Cols>())...};
  }
  static Kernel At(int i, int j) {
    static constexpr auto table = Table(std::make_index_sequence<Rows>());
    return i >= 1 && i <= Rows && j >= 1 && j <= Cols ? table[i - 1][j - 1] : nullptr;
  }
};

// The one-input-channel weight gradient (PixelLaneWeightGradArgs): C x T
// accumulators of 16 pixels each; per 16 pixels, T input loads (the kernel row's taps
// are shifted copies of one input row) and C output-gradient loads, C * T
// multiply-adds.
template <typename Ops>
struct PixelLaneWeightGradTiles {
  using Vec = typename Ops::Vec;

  template <int C, int T>
  static void Tile(const PixelLaneWeightGradArgs& a) {
    Vec acc[C][T];
#pragma GCC unroll 4
    for (int c = 0; c < C; ++c) {
#pragma GCC unroll 8
      for (int t = 0; t < T; ++t) acc[c][t] = Ops::Zero();
    }
    int64_t offset[T];
#pragma GCC unroll 8
    for (int t = 0; t < T; ++t) offset[t] = a.tap_offsets[t];
    for (int row = 0; row < a.rows; ++row) {
      const float* x = a.x_rows[row];
      const float* dy = a.dy_rows[row];
      for (int p = 0; p < a.row_pixels; p += 16) {
        Vec in[T];
#pragma GCC unroll 8
        for (int t = 0; t < T; ++t) in[t] = Ops::Load(x + offset[t] + p);
#pragma GCC unroll 4
        for (int c = 0; c < C; ++c) {
          const Vec g = Ops::Load(dy + c * a.dy_channel + p);
#pragma GCC unroll 8
          for (int t = 0; t < T; ++t) acc[c][t] = Ops::MulAdd(in[t], g, acc[c][t]);
        }
      }
    }
#pragma GCC unroll 4
    for (int c = 0; c < C; ++c) {
#pragma GCC unroll 8
      for (int t = 0; t < T; ++t) Ops::Store(a.out + (c * T + t) * 16, acc[c][t], 16);
    }
  }

  // The kernel for 1 <= channels <= MaxChannels, 1 <= taps <= kMaxPixelLaneTaps.
  template <int MaxChannels>
  static PixelLaneWeightGradKernel For(int channels, int taps) {
    return KernelGrid<PixelLaneWeightGradTiles, PixelLaneWeightGradKernel, MaxChannels, kMaxPixelLaneTaps>::At(
        channels, taps);
  }
};

// The one-input-channel forward (PixelLaneConvArgs): C x V accumulators of 16 pixels;
// per tap, V input loads and C weight broadcasts for C * V multiply-adds.
template <typename Ops>
struct PixelLaneConvTiles {
  using Vec = typename Ops::Vec;

  template <int C, int V>
  static void Tile(const PixelLaneConvArgs& a) {
    Vec acc[C][V];
#pragma GCC unroll 8
    for (int c = 0; c < C; ++c) {
#pragma GCC unroll 8
      for (int v = 0; v < V; ++v) acc[c][v] = Ops::Zero();
    }
    const int k = a.kernel;
    for (int kh = 0; kh < k; ++kh) {
      const float* x = a.x_rows[kh];
      for (int kw = 0; kw < k; ++kw) {
        const float* tap = x + a.tap_offsets[kw];
        Vec in[V];
#pragma GCC unroll 8
        for (int v = 0; v < V; ++v) in[v] = Ops::Load(tap + 16 * v);
        const float* w = a.weights + kh * k + kw;
#pragma GCC unroll 8
        for (int c = 0; c < C; ++c) {
          const Vec weight = Ops::Broadcast(w + c * k * k);
#pragma GCC unroll 8
          for (int v = 0; v < V; ++v) acc[c][v] = Ops::MulAdd(in[v], weight, acc[c][v]);
        }
      }
    }
#pragma GCC unroll 8
    for (int c = 0; c < C; ++c) {
      const Vec scale = Ops::Broadcast(a.scale + c), shift = Ops::Broadcast(a.shift + c);
#pragma GCC unroll 8
      for (int v = 0; v < V; ++v) {
        Vec y = Ops::MulAdd(acc[c][v], scale, shift);
        if (a.relu) y = Ops::ClampAtZero(y);
        Ops::Store(a.out + c * a.out_channel + 16 * v, y, 16);
      }
    }
  }

  // The kernel for 1 <= channels <= MaxChannels, 1 <= vectors <= MaxVectors.
  template <int MaxChannels, int MaxVectors>
  static PixelLaneConvKernel For(int channels, int vectors) {
    return KernelGrid<PixelLaneConvTiles, PixelLaneConvKernel, MaxChannels, MaxVectors>::At(channels, vectors);
  }
};

namespace {

// Vector blocks per output-channel group and tile sizes for levels with 32 vector
// registers (AVX-512; the portable level mirrors it): wide groups reuse each broadcast
// input more, but must not be mostly zero padding; the accumulators, B weight vectors
// and one broadcast input fit in the registers.
[[maybe_unused]] int WideBlocksFor(int cout) {
  if (cout <= 16) return 1;
  if (cout % 64 == 0) return 4;
  return 2;
}
constexpr int WideTileUnits(int blocks, int window_pixels) {
  return (blocks == 1 ? 16 : blocks == 2 ? 12 : 6) / window_pixels;
}

}  // namespace
}  // namespace nanotune::nn
