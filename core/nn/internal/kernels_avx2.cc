// The AVX2 level's kernels (kernel_table.h), for the ground laptops without AVX-512
// (AMD before Zen 4, Intel consumer parts). Compiled with -mavx2 -mfma -mbmi2
// (cmake/NanotuneIsa.cmake); everything here is local to this unit. Data movement,
// masks and pool codes give the AVX-512 level's bits; float sums agree within the
// float tests' bounds.
#define Eigen nanotune_eigen_avx2
#include "core/nn/internal/gemm_impl.h"
#include "core/nn/internal/channel_kernels_impl.h"

#include <immintrin.h>

#include <cstdint>
#include <cstring>

#include "core/nn/internal/conv_tile_impl.h"
#include "core/nn/internal/kernel_table.h"

namespace nanotune::nn {
namespace {

// The first n lanes of 8 (n <= 0: none, n >= 8: all), as a maskload/maskstore mask.
inline __m256i FirstLanes(int n) {
  return _mm256_cmpgt_epi32(_mm256_set1_epi32(n), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
}

// 16 lanes as two 8-lane registers: the weights keep the AVX-512 level's packing.
struct Avx2Ops {
  struct Vec {
    __m256 lo, hi;
  };
  static Vec Zero() { return {_mm256_setzero_ps(), _mm256_setzero_ps()}; }
  static Vec Load(const float* p) { return {_mm256_loadu_ps(p), _mm256_loadu_ps(p + 8)}; }
  static Vec Broadcast(const float* p) {
    const __m256 x = _mm256_broadcast_ss(p);
    return {x, x};
  }
  static Vec MulAdd(Vec a, Vec b, Vec c) {
    return {_mm256_fmadd_ps(a.lo, b.lo, c.lo), _mm256_fmadd_ps(a.hi, b.hi, c.hi)};
  }
  // a > b ? a : b (vmaxps returns its second operand unless the first is greater).
  static Vec Max(Vec a, Vec b) { return {_mm256_max_ps(a.lo, b.lo), _mm256_max_ps(a.hi, b.hi)}; }
  static Vec ClampAtZero(Vec a) { return Max(Zero(), a); }  // NaN stays NaN
  static void Store(float* p, Vec v, int lanes) {
    if (lanes >= 16) {
      _mm256_storeu_ps(p, v.lo);
      _mm256_storeu_ps(p + 8, v.hi);
    } else if (lanes > 0) {
      _mm256_maskstore_ps(p, FirstLanes(lanes), v.lo);
      _mm256_maskstore_ps(p + 8, FirstLanes(lanes - 8), v.hi);
    }
  }
  // 16 registers: 2 R B accumulators, 2 B weights and one broadcast input. (Four
  // blocks spill; blocks_for never asks for them, but weights packed for another
  // level still run.)
  static constexpr int MaxTileUnits(int blocks, int window_pixels) {
    return window_pixels == 1 ? (blocks == 1 ? 6 : blocks == 2 ? 2 : 1) : 1;
  }
};
using Tiles = ConvTiles<Avx2Ops>;

int BlocksFor(int) { return 1; }

// Weight-gradient tiles of 6 channels x 16 taps: 12 accumulator registers, two for the
// input and one broadcast.
using WeightGradTile = WeightGradTiles<Avx2Ops>;
constexpr int kWeightGradChannels = 6;
int WeightGradBlocksFor(int) { return 1; }
WeightGradKernel WeightGradKernelFor(int blocks) {
  return blocks == 1 ? &WeightGradTile::Tile<1, kWeightGradChannels> : nullptr;
}

// One-input-channel forward: 2 channels x 2 vectors, 8 accumulator registers, 4 for
// the inputs and one broadcast weight.
constexpr int kLaneConvChannels = 2;
constexpr int kLaneConvVectors = 2;

// No one-input-channel weight gradient (lane_wgrad_channels 0): in the 16 registers
// its tiles (2 channels x 2 taps, 4 x 1 tried) ran slower than im2col + Eigen's GEMM.

// 8 x 8 blocks through registers, partial blocks with masked loads and stores (the
// direct convolution's tiles are 6 pixels wide, and feature rows 5, 10, 20 or 40).
void Transpose(const float* src, int64_t src_stride, int rows, int cols, float* dst, int64_t dst_stride) {
  if (rows == 1 || cols == 1) {  // a strided copy (one channel, or one pixel)
    for (int i = 0; i < rows; ++i) {
      for (int j = 0; j < cols; ++j) dst[j * dst_stride + i] = src[i * src_stride + j];
    }
    return;
  }
  for (int i0 = 0; i0 < rows; i0 += 8) {
    const int block_rows = rows - i0 < 8 ? rows - i0 : 8;
    const __m256i row_mask = FirstLanes(block_rows);
    for (int j0 = 0; j0 < cols; j0 += 8) {
      const int block_cols = cols - j0 < 8 ? cols - j0 : 8;
      const __m256i col_mask = FirstLanes(block_cols);
      __m256 r[8], t[8];
      for (int i = 0; i < 8; ++i) {
        r[i] = i < block_rows ? _mm256_maskload_ps(src + (i0 + i) * src_stride + j0, col_mask) : _mm256_setzero_ps();
      }
      for (int i = 0; i < 4; ++i) {
        t[2 * i] = _mm256_unpacklo_ps(r[2 * i], r[2 * i + 1]);
        t[2 * i + 1] = _mm256_unpackhi_ps(r[2 * i], r[2 * i + 1]);
      }
      for (int i = 0; i < 2; ++i) {
        r[4 * i] = _mm256_shuffle_ps(t[4 * i], t[4 * i + 2], _MM_SHUFFLE(1, 0, 1, 0));
        r[4 * i + 1] = _mm256_shuffle_ps(t[4 * i], t[4 * i + 2], _MM_SHUFFLE(3, 2, 3, 2));
        r[4 * i + 2] = _mm256_shuffle_ps(t[4 * i + 1], t[4 * i + 3], _MM_SHUFFLE(1, 0, 1, 0));
        r[4 * i + 3] = _mm256_shuffle_ps(t[4 * i + 1], t[4 * i + 3], _MM_SHUFFLE(3, 2, 3, 2));
      }
      for (int j = 0; j < 4; ++j) {
        t[j] = _mm256_permute2f128_ps(r[j], r[j + 4], 0x20);
        t[j + 4] = _mm256_permute2f128_ps(r[j], r[j + 4], 0x31);
      }
      for (int j = 0; j < block_cols; ++j) _mm256_maskstore_ps(dst + (j0 + j) * dst_stride + i0, row_mask, t[j]);
    }
  }
}

// The even and odd values of src[0, 16).
inline __m256 Evens(const float* src) {
  const __m256 mixed = _mm256_shuffle_ps(_mm256_loadu_ps(src), _mm256_loadu_ps(src + 8), _MM_SHUFFLE(2, 0, 2, 0));
  return _mm256_castpd_ps(_mm256_permute4x64_pd(_mm256_castps_pd(mixed), _MM_SHUFFLE(3, 1, 2, 0)));
}
inline __m256 Odds(const float* src) {
  const __m256 mixed = _mm256_shuffle_ps(_mm256_loadu_ps(src), _mm256_loadu_ps(src + 8), _MM_SHUFFLE(3, 1, 3, 1));
  return _mm256_castpd_ps(_mm256_permute4x64_pd(_mm256_castps_pd(mixed), _MM_SHUFFLE(3, 1, 2, 0)));
}
// (a0, b0, a1, b1, ..., a7, b7) as two registers.
inline void Interleave(__m256 a, __m256 b, float* dst) {
  const __m256 lo = _mm256_unpacklo_ps(a, b), hi = _mm256_unpackhi_ps(a, b);
  _mm256_storeu_ps(dst, _mm256_permute2f128_ps(lo, hi, 0x20));
  _mm256_storeu_ps(dst + 8, _mm256_permute2f128_ps(lo, hi, 0x31));
}

void GatherEven(const float* src, int count, float* dst) {
  int i = 0;
  // The last vector reads src[2 i + 15]; stop while that stays inside the row.
  for (; i + 8 < count; i += 8) _mm256_storeu_ps(dst + i, Evens(src + 2 * i));
  for (; i < count; ++i) dst[i] = src[2 * i];
}

void ScatterAddEven(const float* src, int count, float* dst) {
  int i = 0;
  // Odd positions get + 0: the last vector touches dst[2 i + 15], inside the row.
  for (; i + 8 < count; i += 8) {
    alignas(32) float spread[16];
    Interleave(_mm256_loadu_ps(src + i), _mm256_setzero_ps(), spread);
    _mm256_storeu_ps(dst + 2 * i, _mm256_add_ps(_mm256_loadu_ps(dst + 2 * i), _mm256_load_ps(spread)));
    _mm256_storeu_ps(dst + 2 * i + 8, _mm256_add_ps(_mm256_loadu_ps(dst + 2 * i + 8), _mm256_load_ps(spread + 8)));
  }
  for (; i < count; ++i) dst[2 * i] += src[i];
}

// Lane k of the result is all ones when bit k of `bits` is set (k < 8).
inline __m256 LaneMask(uint32_t bits) {
  const __m256i lane_bit = _mm256_setr_epi32(1, 2, 4, 8, 16, 32, 64, 128);
  const __m256i set = _mm256_and_si256(_mm256_set1_epi32(static_cast<int>(bits)), lane_bit);
  return _mm256_castsi256_ps(_mm256_cmpeq_epi32(set, lane_bit));
}

void PackPositive(const float* values, int64_t count, uint64_t* mask) {
  int64_t i = 0;
  const __m256 zero = _mm256_setzero_ps();
  for (; i + 64 <= count; i += 64) {
    uint64_t word = 0;
    for (int q = 0; q < 8; ++q) {
      const __m256 positive = _mm256_cmp_ps(_mm256_loadu_ps(values + i + 8 * q), zero, _CMP_GT_OQ);
      word |= static_cast<uint64_t>(_mm256_movemask_ps(positive)) << (8 * q);
    }
    mask[i >> 6] = word;
  }
  for (; i < count; i += 64) {
    uint64_t word = 0;
    const int64_t len = count - i < 64 ? count - i : 64;
    for (int64_t b = 0; b < len; ++b) word |= static_cast<uint64_t>(values[i + b] > 0.0f) << b;
    mask[i >> 6] = word;
  }
}

void ApplyMask(const uint64_t* mask, const float* in, float scale, int64_t count, float* out) {
  int64_t i = 0;
  const __m256 s = _mm256_set1_ps(scale);
  for (; i + 64 <= count; i += 64) {
    const uint64_t word = mask[i >> 6];
    for (int q = 0; q < 8; ++q) {
      const __m256 keep = LaneMask(static_cast<uint32_t>(word >> (8 * q)) & 0xFF);
      _mm256_storeu_ps(out + i + 8 * q, _mm256_and_ps(keep, _mm256_mul_ps(_mm256_loadu_ps(in + i + 8 * q), s)));
    }
  }
  for (; i < count; ++i) out[i] = ((mask[i >> 6] >> (i & 63)) & 1) ? in[i] * scale : 0.0f;
}

// The four values of 8 neighbouring 2x2 / stride-2 windows of rows r0 and r1 (16
// values each): lane k holds window k's (a b / c d).
struct Windows8 {
  __m256 a, b, c, d;
};
inline Windows8 LoadWindows8(const float* r0, const float* r1) { return {Evens(r0), Odds(r0), Evens(r1), Odds(r1)}; }

// Which of a window's values is its first maximum (PyTorch: a later value is taken
// only when strictly greater).
struct FirstMax8 {
  __m256 take_b, take_d, take_bottom;
  explicit FirstMax8(const Windows8& v)
      : take_b(_mm256_cmp_ps(v.b, v.a, _CMP_GT_OQ)), take_d(_mm256_cmp_ps(v.d, v.c, _CMP_GT_OQ)) {
    take_bottom = _mm256_cmp_ps(_mm256_blendv_ps(v.c, v.d, take_d), _mm256_blendv_ps(v.a, v.b, take_b), _CMP_GT_OQ);
  }
  // The values of `w` at the maxima (w: these windows, or others of the same shape).
  __m256 Select(const Windows8& w) const {
    return _mm256_blendv_ps(_mm256_blendv_ps(w.a, w.b, take_b), _mm256_blendv_ps(w.c, w.d, take_d), take_bottom);
  }
  // 2 bits each (kh * 2 + kw), output k at bits 2k.
  uint32_t Codes() const {
    const uint32_t bits_b = _mm256_movemask_ps(take_b), bits_d = _mm256_movemask_ps(take_d);
    const uint32_t bits_bottom = _mm256_movemask_ps(take_bottom);
    const uint32_t kw = (bits_bottom & bits_d) | (~bits_bottom & bits_b & 0xFF);
    return _pdep_u32(kw, 0x5555u) | _pdep_u32(bits_bottom, 0xAAAAu);
  }
};

// 8 windows of rows r0 and r1 at a time, each group of 16 outputs giving one word of
// codes. A row's last outputs (outputs % 16) run on zero-padded copies of their values,
// whose extra windows are dropped.
template <typename Group>
void ForEachGroupOf16(const float* r0, const float* r1, int outputs, const Group& group) {
  const int whole = outputs / 16 * 16;
  for (int o = 0; o < whole; o += 16) group(r0 + 2 * o, r1 + 2 * o, o, 16);
  if (whole == outputs) return;
  alignas(32) float t0[32] = {}, t1[32] = {};
  std::memcpy(t0, r0 + 2 * whole, sizeof(float) * 2 * (outputs - whole));
  std::memcpy(t1, r1 + 2 * whole, sizeof(float) * 2 * (outputs - whole));
  group(t0, t1, whole, outputs - whole);
}

inline uint32_t LowCodes(uint32_t codes, int count) { return count == 16 ? codes : codes & ((1u << (2 * count)) - 1); }

void MaxPool2x2(const float* r0, const float* r1, int outputs, float* out, uint32_t* codes) {
  ForEachGroupOf16(r0, r1, outputs, [&](const float* g0, const float* g1, int o, int count) {
    alignas(32) float maxima[16];
    uint32_t word = 0;
    for (int half = 0; half < 2; ++half) {
      const Windows8 v = LoadWindows8(g0 + 16 * half, g1 + 16 * half);
      const FirstMax8 max(v);
      _mm256_store_ps(maxima + 8 * half, max.Select(v));
      word |= max.Codes() << (16 * half);
    }
    std::memcpy(out + o, maxima, sizeof(float) * count);
    codes[o / 16] = LowCodes(word, count);
  });
}

void AffineMaxPool2x2(const float* r0, const float* r1, float scale, float shift, int outputs, float* out,
                      float* x_at_max, uint32_t* codes) {
  const __m256 s = _mm256_set1_ps(scale), t = _mm256_set1_ps(shift);
  ForEachGroupOf16(r0, r1, outputs, [&](const float* g0, const float* g1, int o, int count) {
    alignas(32) float maxima[16], inputs[16];
    uint32_t word = 0;
    for (int half = 0; half < 2; ++half) {
      const Windows8 x = LoadWindows8(g0 + 16 * half, g1 + 16 * half);
      const Windows8 v = {_mm256_fmadd_ps(x.a, s, t), _mm256_fmadd_ps(x.b, s, t), _mm256_fmadd_ps(x.c, s, t),
                          _mm256_fmadd_ps(x.d, s, t)};
      const FirstMax8 max(v);
      _mm256_store_ps(maxima + 8 * half, max.Select(v));
      _mm256_store_ps(inputs + 8 * half, max.Select(x));
      word |= max.Codes() << (16 * half);
    }
    std::memcpy(out + o, maxima, sizeof(float) * count);
    std::memcpy(x_at_max + o, inputs, sizeof(float) * count);
    codes[o / 16] = LowCodes(word, count);
  });
}

// Routes 8 gradients (codes as MaxPool2x2x8's) to their argmax positions in rows
// r0 and r1 (16 values each), zero elsewhere.
inline void MaxPool2x2x8Backward(uint32_t codes, const float* g, float* r0, float* r1) {
  const uint32_t kw = _pext_u32(codes, 0x5555u), kh = _pext_u32(codes, 0xAAAAu);
  const __m256 value = _mm256_loadu_ps(g);
  const __m256 a = _mm256_and_ps(LaneMask(~kh & ~kw & 0xFF), value);
  const __m256 b = _mm256_and_ps(LaneMask(~kh & kw & 0xFF), value);
  const __m256 c = _mm256_and_ps(LaneMask(kh & ~kw & 0xFF), value);
  const __m256 d = _mm256_and_ps(LaneMask(kh & kw), value);
  Interleave(a, b, r0);
  Interleave(c, d, r1);
}

void MaxPool2x2Backward(const uint32_t* codes, const float* g, int outputs, float* r0, float* r1) {
  const int whole = outputs / 16 * 16;
  for (int o = 0; o < whole; o += 16, ++codes) {
    MaxPool2x2x8Backward(*codes & 0xFFFF, g + o, r0 + 2 * o, r1 + 2 * o);
    MaxPool2x2x8Backward(*codes >> 16, g + o + 8, r0 + 2 * o + 16, r1 + 2 * o + 16);
  }
  if (whole == outputs) return;
  // The last outputs through zero-padded copies.
  const int count = outputs - whole;
  alignas(32) float t_g[16] = {}, t0[32], t1[32];
  std::memcpy(t_g, g + whole, sizeof(float) * count);
  MaxPool2x2x8Backward(*codes & 0xFFFF, t_g, t0, t1);
  MaxPool2x2x8Backward(*codes >> 16, t_g + 8, t0 + 16, t1 + 16);
  std::memcpy(r0 + 2 * whole, t0, sizeof(float) * 2 * count);
  std::memcpy(r1 + 2 * whole, t1, sizeof(float) * 2 * count);
}

constexpr KernelTable MakeTable() {
  KernelTable table = EigenKernelTable();
  table.isa = Isa::kAvx2;
  table.blocks_for = &BlocksFor;
  table.max_tile_units = &Tiles::MaxUnits;
  table.tile_kernel = &Tiles::For;
  table.wgrad_channels = kWeightGradChannels;
  table.wgrad_blocks_for = &WeightGradBlocksFor;
  table.wgrad_kernel = &WeightGradKernelFor;
  table.lane_conv_channels = kLaneConvChannels;
  table.lane_conv_vectors = kLaneConvVectors;
  table.lane_conv_kernel = &PixelLaneConvTiles<Avx2Ops>::For<kLaneConvChannels, kLaneConvVectors>;
  table.transpose = &Transpose;
  table.gather_even = &GatherEven;
  table.scatter_add_even = &ScatterAddEven;
  table.pack_positive = &PackPositive;
  table.apply_mask = &ApplyMask;
  table.pool_vector = 16;
  table.max_pool_2x2 = &MaxPool2x2;
  table.affine_max_pool_2x2 = &AffineMaxPool2x2;
  table.max_pool_2x2_backward = &MaxPool2x2Backward;
  return table;
}
constexpr KernelTable kTable = MakeTable();

}  // namespace

const KernelTable& Avx2KernelTable() { return kTable; }

}  // namespace nanotune::nn
