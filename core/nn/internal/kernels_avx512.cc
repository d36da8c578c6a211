// The AVX-512 level's kernels (kernel_table.h). Compiled with -mavx512f/bw/dq/vl/vnni,
// -mbmi2 and -mfma (cmake/NanotuneIsa.cmake); everything here is local to this unit.
#define Eigen nanotune_eigen_avx512
#include "core/nn/internal/gemm_impl.h"
#include "core/nn/internal/channel_kernels_impl.h"

#include <immintrin.h>

#include <cstdint>

#include "core/nn/internal/conv_tile_impl.h"
#include "core/nn/internal/kernel_table.h"

namespace nanotune::nn {
namespace {

struct Avx512Ops {
  using Vec = __m512;
  static Vec Zero() { return _mm512_setzero_ps(); }
  static Vec Load(const float* p) { return _mm512_loadu_ps(p); }
  static Vec Broadcast(const float* p) { return _mm512_set1_ps(*p); }
  static Vec MulAdd(Vec a, Vec b, Vec c) { return _mm512_fmadd_ps(a, b, c); }
  // (The maskz form: GCC 12 warns about the undefined source operand of plain _mm512_max_ps.)
  static Vec Max(Vec a, Vec b) { return _mm512_maskz_max_ps(0xffff, a, b); }
  static Vec ClampAtZero(Vec a) { return Max(_mm512_setzero_ps(), a); }  // NaN stays NaN
  static void Store(float* p, Vec v, int lanes) {
    if (lanes >= 16) {
      _mm512_storeu_ps(p, v);
    } else if (lanes > 0) {
      _mm512_mask_storeu_ps(p, static_cast<__mmask16>((1u << lanes) - 1), v);
    }
  }
  static constexpr int MaxTileUnits(int blocks, int window_pixels) { return WideTileUnits(blocks, window_pixels); }
};
using Tiles = ConvTiles<Avx512Ops>;

// Weight-gradient tiles of 8 channels x 16 B taps: 8 B accumulators, B inputs and one
// broadcast in the 32 registers; three blocks (every 3x3 kernel row of 16 c channels)
// load 11 vectors per 24 multiply-adds.
using WeightGradTile = WeightGradTiles<Avx512Ops>;
constexpr int kWeightGradChannels = 8;
int WeightGradBlocksFor(int row_vectors) { return row_vectors % 3 == 0 ? 3 : row_vectors % 2 == 0 ? 2 : 1; }
WeightGradKernel WeightGradKernelFor(int blocks) {
  switch (blocks) {
    case 1: return &WeightGradTile::Tile<1, kWeightGradChannels>;
    case 2: return &WeightGradTile::Tile<2, kWeightGradChannels>;
    case 3: return &WeightGradTile::Tile<3, kWeightGradChannels>;
    default: return nullptr;
  }
}

// One-input-channel weight gradient: 4 channels x 5 taps, 20 accumulators, 5 inputs
// and one output gradient in the 32 registers.
constexpr int kPixelLaneChannels = 4;
constexpr int kPixelLaneTaps = 5;
// One-input-channel forward: 4 channels x 5 vectors (a row of 80 pixels), 20
// accumulators, 5 inputs and one broadcast weight.
constexpr int kLaneConvChannels = 4;
constexpr int kLaneConvVectors = 5;

// 16 x 16 blocks through registers (partial blocks with masked loads and stores).
void Transpose(const float* src, int64_t src_stride, int rows, int cols, float* dst, int64_t dst_stride) {
  if (rows == 1 || cols == 1) {  // a strided copy (one channel, or one pixel)
    for (int i = 0; i < rows; ++i) {
      for (int j = 0; j < cols; ++j) dst[j * dst_stride + i] = src[i * src_stride + j];
    }
    return;
  }
  for (int i0 = 0; i0 < rows; i0 += 16) {
    const int block_rows = rows - i0 < 16 ? rows - i0 : 16;
    const __mmask16 row_mask = static_cast<__mmask16>((1u << block_rows) - 1);
    for (int j0 = 0; j0 < cols; j0 += 16) {
      const int block_cols = cols - j0 < 16 ? cols - j0 : 16;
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
}

void GatherEven(const float* src, int count, float* dst) {
  int i = 0;
  const __m512i even = _mm512_set_epi32(30, 28, 26, 24, 22, 20, 18, 16, 14, 12, 10, 8, 6, 4, 2, 0);
  // The last vector reads src[2 i + 31]; stop while that stays inside the row.
  for (; i + 16 < count; i += 16) {
    _mm512_storeu_ps(dst + i, _mm512_permutex2var_ps(_mm512_loadu_ps(src + 2 * i), even,
                                                     _mm512_loadu_ps(src + 2 * i + 16)));
  }
  for (; i < count; ++i) dst[i] = src[2 * i];
}

void ScatterAddEven(const float* src, int count, float* dst) {
  int i = 0;
  const __m512i lo = _mm512_set_epi32(23, 7, 22, 6, 21, 5, 20, 4, 19, 3, 18, 2, 17, 1, 16, 0);
  const __m512i hi = _mm512_set_epi32(31, 15, 30, 14, 29, 13, 28, 12, 27, 11, 26, 10, 25, 9, 24, 8);
  const __m512 zero = _mm512_setzero_ps();
  // Odd positions get + 0: the last vector touches dst[2 i + 31], inside the row.
  for (; i + 16 < count; i += 16) {
    const __m512 v = _mm512_loadu_ps(src + i);
    _mm512_storeu_ps(dst + 2 * i, _mm512_add_ps(_mm512_loadu_ps(dst + 2 * i), _mm512_permutex2var_ps(v, lo, zero)));
    _mm512_storeu_ps(dst + 2 * i + 16,
                     _mm512_add_ps(_mm512_loadu_ps(dst + 2 * i + 16), _mm512_permutex2var_ps(v, hi, zero)));
  }
  for (; i < count; ++i) dst[2 * i] += src[i];
}

void PackPositive(const float* values, int64_t count, uint64_t* mask) {
  int64_t i = 0;
  const __m512 zero = _mm512_setzero_ps();
  for (; i + 64 <= count; i += 64) {
    uint64_t word = 0;
    for (int q = 0; q < 4; ++q) {
      const __mmask16 bits = _mm512_cmp_ps_mask(_mm512_loadu_ps(values + i + 16 * q), zero, _CMP_GT_OQ);
      word |= static_cast<uint64_t>(bits) << (16 * q);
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
  const __m512 s = _mm512_set1_ps(scale);
  for (; i + 64 <= count; i += 64) {
    const uint64_t word = mask[i >> 6];
    for (int q = 0; q < 4; ++q) {
      const __mmask16 bits = static_cast<__mmask16>(word >> (16 * q));
      _mm512_storeu_ps(out + i + 16 * q, _mm512_maskz_mul_ps(bits, _mm512_loadu_ps(in + i + 16 * q), s));
    }
  }
  for (; i < count; ++i) out[i] = ((mask[i >> 6] >> (i & 63)) & 1) ? in[i] * scale : 0.0f;
}

// Masks of the first `count` lanes (count <= 16), and of the values of rows r0/r1 that
// `count` windows read, in two vectors of 16.
inline __mmask16 FirstLanes(int count) { return static_cast<__mmask16>((1u << count) - 1); }
struct RowMasks {
  __mmask16 lo, hi;
  explicit RowMasks(int windows)
      : lo(FirstLanes(windows >= 8 ? 16 : 2 * windows)), hi(FirstLanes(windows > 8 ? 2 * windows - 16 : 0)) {}
};

// The four values of `count` (<= 16) neighbouring 2x2 / stride-2 windows of rows r0 and
// r1: lane k holds window k's (a b / c d); lanes past count are zero.
struct Windows16 {
  __m512 a, b, c, d;
};
inline Windows16 LoadWindows16(const float* r0, const float* r1, int count) {
  const __m512i even = _mm512_set_epi32(30, 28, 26, 24, 22, 20, 18, 16, 14, 12, 10, 8, 6, 4, 2, 0);
  const __m512i odd = _mm512_set_epi32(31, 29, 27, 25, 23, 21, 19, 17, 15, 13, 11, 9, 7, 5, 3, 1);
  const RowMasks m(count);
  const __m512 r0_lo = _mm512_maskz_loadu_ps(m.lo, r0), r0_hi = _mm512_maskz_loadu_ps(m.hi, r0 + 16);
  const __m512 r1_lo = _mm512_maskz_loadu_ps(m.lo, r1), r1_hi = _mm512_maskz_loadu_ps(m.hi, r1 + 16);
  return {_mm512_permutex2var_ps(r0_lo, even, r0_hi), _mm512_permutex2var_ps(r0_lo, odd, r0_hi),
          _mm512_permutex2var_ps(r1_lo, even, r1_hi), _mm512_permutex2var_ps(r1_lo, odd, r1_hi)};
}

// Which of a window's values is its first maximum (PyTorch: a later value is taken
// only when strictly greater).
struct FirstMax16 {
  __mmask16 take_b, take_d, take_bottom;
  explicit FirstMax16(const Windows16& v)
      : take_b(_mm512_cmp_ps_mask(v.b, v.a, _CMP_GT_OQ)), take_d(_mm512_cmp_ps_mask(v.d, v.c, _CMP_GT_OQ)) {
    take_bottom = _mm512_cmp_ps_mask(_mm512_mask_mov_ps(v.c, take_d, v.d), _mm512_mask_mov_ps(v.a, take_b, v.b),
                                     _CMP_GT_OQ);
  }
  // The values of `w` at the maxima (w: these windows, or others of the same shape).
  __m512 Select(const Windows16& w) const {
    return _mm512_mask_mov_ps(_mm512_mask_mov_ps(w.a, take_b, w.b), take_bottom, _mm512_mask_mov_ps(w.c, take_d, w.d));
  }
  // 2 bits each (kh * 2 + kw), output k at bits 2k, for the first `count` outputs.
  uint32_t Codes(int count) const {
    const uint32_t kw = (take_bottom & take_d) | (~take_bottom & take_b & 0xFFFF);
    const uint32_t codes = _pdep_u32(kw, 0x55555555u) | _pdep_u32(take_bottom, 0xAAAAAAAAu);
    return count == 16 ? codes : codes & ((1u << (2 * count)) - 1);
  }
};

void MaxPool2x2(const float* r0, const float* r1, int outputs, float* out, uint32_t* codes) {
  for (int o = 0; o < outputs; o += 16) {
    const int count = outputs - o < 16 ? outputs - o : 16;
    const Windows16 v = LoadWindows16(r0 + 2 * o, r1 + 2 * o, count);
    const FirstMax16 max(v);
    _mm512_mask_storeu_ps(out + o, FirstLanes(count), max.Select(v));
    *codes++ = max.Codes(count);
  }
}

void AffineMaxPool2x2(const float* r0, const float* r1, float scale, float shift, int outputs, float* out,
                      float* x_at_max, uint32_t* codes) {
  const __m512 s = _mm512_set1_ps(scale), t = _mm512_set1_ps(shift);
  for (int o = 0; o < outputs; o += 16) {
    const int count = outputs - o < 16 ? outputs - o : 16;
    const Windows16 x = LoadWindows16(r0 + 2 * o, r1 + 2 * o, count);
    const Windows16 v = {_mm512_fmadd_ps(x.a, s, t), _mm512_fmadd_ps(x.b, s, t), _mm512_fmadd_ps(x.c, s, t),
                         _mm512_fmadd_ps(x.d, s, t)};
    const FirstMax16 max(v);
    _mm512_mask_storeu_ps(out + o, FirstLanes(count), max.Select(v));
    _mm512_mask_storeu_ps(x_at_max + o, FirstLanes(count), max.Select(x));
    *codes++ = max.Codes(count);
  }
}

// Routes `count` (<= 16) gradients to their argmax positions in rows r0 and r1, zero
// elsewhere.
inline void MaxPool2x2x16Backward(uint32_t codes, const float* g, int count, float* r0, float* r1) {
  const __m512i lo = _mm512_set_epi32(23, 7, 22, 6, 21, 5, 20, 4, 19, 3, 18, 2, 17, 1, 16, 0);
  const __m512i hi = _mm512_set_epi32(31, 15, 30, 14, 29, 13, 28, 12, 27, 11, 26, 10, 25, 9, 24, 8);
  const __mmask16 kw = static_cast<__mmask16>(_pext_u32(codes, 0x55555555u));
  const __mmask16 kh = static_cast<__mmask16>(_pext_u32(codes, 0xAAAAAAAAu));
  const __m512 value = _mm512_maskz_loadu_ps(FirstLanes(count), g);
  const __m512 a = _mm512_maskz_mov_ps(~kh & ~kw, value), b = _mm512_maskz_mov_ps(~kh & kw, value);
  const __m512 c = _mm512_maskz_mov_ps(kh & ~kw, value), d = _mm512_maskz_mov_ps(kh & kw, value);
  const RowMasks m(count);
  _mm512_mask_storeu_ps(r0, m.lo, _mm512_permutex2var_ps(a, lo, b));
  _mm512_mask_storeu_ps(r0 + 16, m.hi, _mm512_permutex2var_ps(a, hi, b));
  _mm512_mask_storeu_ps(r1, m.lo, _mm512_permutex2var_ps(c, lo, d));
  _mm512_mask_storeu_ps(r1 + 16, m.hi, _mm512_permutex2var_ps(c, hi, d));
}

void MaxPool2x2Backward(const uint32_t* codes, const float* g, int outputs, float* r0, float* r1) {
  for (int o = 0; o < outputs; o += 16) {
    MaxPool2x2x16Backward(*codes++, g + o, outputs - o < 16 ? outputs - o : 16, r0 + 2 * o, r1 + 2 * o);
  }
}

constexpr KernelTable MakeTable() {
  KernelTable table = EigenKernelTable();
  table.isa = Isa::kAvx512;
  table.blocks_for = &WideBlocksFor;
  table.max_tile_units = &Tiles::MaxUnits;
  table.tile_kernel = &Tiles::For;
  table.wgrad_channels = kWeightGradChannels;
  table.wgrad_blocks_for = &WeightGradBlocksFor;
  table.wgrad_kernel = &WeightGradKernelFor;
  table.lane_wgrad_channels = kPixelLaneChannels;
  table.lane_wgrad_taps = kPixelLaneTaps;
  table.lane_wgrad_kernel = &PixelLaneWeightGradTiles<Avx512Ops>::For<kPixelLaneChannels>;
  table.lane_conv_channels = kLaneConvChannels;
  table.lane_conv_vectors = kLaneConvVectors;
  table.lane_conv_kernel = &PixelLaneConvTiles<Avx512Ops>::For<kLaneConvChannels, kLaneConvVectors>;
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

const KernelTable& Avx512KernelTable() { return kTable; }

}  // namespace nanotune::nn
