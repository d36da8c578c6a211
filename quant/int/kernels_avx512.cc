// The integer kernels at AVX-512 (quant/CMakeLists.txt sets the flags): kernels_loops.h
// compiled for 512-bit registers, and hand-written with VNNI and masked moves for the
// hot ones: the conv forward (direct, or through im2col for features.0), the input
// gradient (a direct transposed conv), the weight gradient, requantisation, max pooling
// and unpooling, im2col's row copies, and Adam's square roots. docs/quant.md, "Host
// kernels", describes each; every one gives the baseline loops' bits.
#include <immintrin.h>

#include <cstring>

#include "quant/int/internal/kernels_isa.h"
#include "quant/int/internal/kernels_loops.h"

namespace nanotune::quant {
namespace {

int64_t Groups(const Stage& s) { return (s.taps() + 3) / 4; }
int64_t PaddedPixels(const Stage& s) { return (int64_t{s.out_pixels()} + 15) / 16 * 16; }

// out[i] = in[2 i] for i < n, 32 at a time: the low bytes of 32 16-bit words. Masked
// loads read nothing past in[2 n - 2].
void CopyEvenBytes(const uint8_t* in, uint8_t* out, int n) {
  for (int i = 0; i < n; i += 32) {
    const int count = n - i < 32 ? n - i : 32;
    const __mmask64 read = (__mmask64{1} << (2 * count - 1)) - 1;  // in[2 i] .. in[2 (i + count - 1)]
    const __m512i words = _mm512_maskz_loadu_epi8(read, in + 2 * i);
    _mm256_mask_storeu_epi8(out + i, static_cast<__mmask32>(count == 32 ? ~0u : (1u << count) - 1),
                            _mm512_cvtepi16_epi8(words));
  }
}

// out[i] = in[i] for i < n, 64 at a time, masked at the end.
void CopyBytes(const uint8_t* in, uint8_t* out, int n) {
  for (int i = 0; i < n; i += 64) {
    const int count = n - i < 64 ? n - i : 64;
    const __mmask64 lanes = count == 64 ? ~__mmask64{0} : (__mmask64{1} << count) - 1;
    _mm512_mask_storeu_epi8(out + i, lanes, _mm512_maskz_loadu_epi8(lanes, in + i));
  }
}

void Im2ColVector(const Stage& s, const uint8_t* x, uint8_t* col) { Im2ColRows(s, x, col, CopyBytes, CopyEvenBytes); }

}  // namespace

void Im2ColAvx512(const Stage& s, const uint8_t* x, uint8_t* col) { Im2ColVector(s, x, col); }

void ForwardAccumulateAvx512(const Stage& s, const uint8_t* x, uint8_t* col, int32_t* acc) {
  ForwardAccumulateLoops(s, x, col, acc);
}

namespace {

// Taps of W^T d InputGradientRows forms at once.
constexpr int kInputGradientTaps = 8;

int64_t PairCount(const Stage& s) { return (s.out_c + 1) / 2; }
int64_t PaddedLength(const Stage& s, int count) { return (int64_t{count} * s.out_pixels() + 31) / 32 * 32; }

__mmask16 FirstLanes16(int64_t n) { return n >= 16 ? __mmask16{0xffff} : static_cast<__mmask16>((1u << n) - 1); }
__mmask32 FirstLanes32(int64_t n) { return n >= 32 ? ~__mmask32{0} : static_cast<__mmask32>((1u << n) - 1); }

// Words of int16 pairs (even[i], odd[i]) for the first `loaded` (1..32) i, as `stored`
// (>= loaded) words at out, zeros past `loaded`; no odd row: zeros in the high halves.
void PairWords(const int16_t* even, const int16_t* odd, int64_t loaded, int64_t stored, uint16_t* out) {
  const __mmask32 mask = FirstLanes32(loaded);
  const __m512i e = _mm512_maskz_loadu_epi16(mask, even);
  const __m512i o = odd != nullptr ? _mm512_maskz_loadu_epi16(mask, odd) : _mm512_setzero_si512();
  // unpack works within 128-bit lanes: interleave, then put the lanes back in order.
  const __m512i lo = _mm512_unpacklo_epi16(e, o), hi = _mm512_unpackhi_epi16(e, o);
  _mm512_mask_storeu_epi32(out, FirstLanes16(stored),
                           _mm512_permutex2var_epi64(lo, _mm512_set_epi64(11, 10, 3, 2, 9, 8, 1, 0), hi));
  if (stored > 16) {
    _mm512_mask_storeu_epi32(out + 32, FirstLanes16(stored - 16),
                             _mm512_permutex2var_epi64(lo, _mm512_set_epi64(15, 14, 7, 6, 13, 12, 5, 4), hi));
  }
}

// 16 words of 4 bytes, word i = (r[0][i], r[1][i], r[2][i], r[3][i]): four byte rows
// (taps or channels) interleaved as vpdpbusd reads them.
__m512i QuadWords(const __m128i (&r)[4]) {
  const __m128i lo01 = _mm_unpacklo_epi8(r[0], r[1]), hi01 = _mm_unpackhi_epi8(r[0], r[1]);
  const __m128i lo23 = _mm_unpacklo_epi8(r[2], r[3]), hi23 = _mm_unpackhi_epi8(r[2], r[3]);
  const __m256i low = _mm256_set_m128i(_mm_unpackhi_epi16(lo01, lo23), _mm_unpacklo_epi16(lo01, lo23));
  const __m256i high = _mm256_set_m128i(_mm_unpackhi_epi16(hi01, hi23), _mm_unpacklo_epi16(hi01, hi23));
  return _mm512_inserti64x4(_mm512_castsi256_si512(low), high, 1);
}

// The sum of a vector's 16 int32 lanes, in int64 (exact).
int64_t SumLanes64(__m512i v) {
  const __m512i low = _mm512_cvtepi32_epi64(_mm512_castsi512_si256(v));
  const __m512i high = _mm512_cvtepi32_epi64(_mm512_extracti64x4_epi64(v, 1));
  return _mm512_reduce_add_epi64(_mm512_add_epi64(low, high));
}

// The direct input gradient of a conv with stride 1 or 2: dx = the transposed conv of
// d, as a correlation of d with the flipped kernel, one sample at a time. With stride
// 2 the inputs split into 4 parity classes (iy % 2, ix % 2), each a stride-1
// correlation over the taps of its parity. d goes into zero-margined planes of channel
// pairs (int16 pairs as words, `width` words a row), so that for class input (u, v),
// computed at virtual pixel u * width + v, tap (ky, kx) reads word
// (u + top + dy) * width + v + left + dx, dy = (a + pad - ky) / s, dx likewise: one run
// of words per tap. Reads past a row's data land in zero margins (width leaves room).
struct TransposedPlanes {
  int top = 0, left = 0, width = 0, rows = 0;
  int64_t plane = 0;          // words per channel-pair plane
  int64_t class_pixels = 0;   // virtual pixels of the largest class, padded to 16
};

TransposedPlanes MakeTransposedPlanes(const Stage& s) {
  TransposedPlanes p;
  const int k = s.kernel, st = s.stride;
  p.top = p.left = k - 1;                                    // covers dy, dx >= -(k - 1)
  const int reach = (st - 1 + s.padding) / st;               // the largest dy, dx
  const int class_h = (s.in_h + st - 1) / st, class_w = (s.in_w + st - 1) / st;
  // Library templates stay out of level units (kernels_loops.h): plain selects.
  p.width = p.left + s.out_w > class_w + reach + 1 ? p.left + s.out_w : class_w + reach + 1;
  p.rows = (p.top + s.out_h > class_h + p.top + reach + 1 ? p.top + s.out_h : class_h + p.top + reach + 1) + 1;
  p.class_pixels = (int64_t{class_h} * p.width + 15) / 16 * 16;
  p.plane = (int64_t{p.rows} * p.width + 16 + 15) / 16 * 16;  // whole vectors: what follows stays aligned
  return p;
}

// Scratch int32 of DirectInputGradient.
int64_t DirectInputGradientScratch(const Stage& s) {
  const TransposedPlanes p = MakeTransposedPlanes(s);
  const int64_t pairs = PairCount(s), area = int64_t{s.kernel} * s.kernel;
  // planes, weight pairs [in_c][tap][pair] (even count: int64 alignment after), the
  // classes' sums [class][in_c][class pixel] int64, a class's tap offsets (int64), taps
  return pairs * p.plane + (int64_t{s.in_c} * area * pairs + 1) / 2 * 2 +
         2 * int64_t{s.stride} * s.stride * s.in_c * p.class_pixels + 3 * area;
}

// The sums of a class's taps for 4 input channels from ic0 and 16 * Blocks virtual
// pixels from v0, into sums [channel][class pixel] (int64). A lane adds two products
// below 2^22 per vpdpwssd, so int32 holds 512 products: taps go in runs of
// 256 / pairs, each run then added in int64.
template <int Blocks>
void TransposedTile(const int32_t* planes, int64_t plane, int64_t pairs, const int32_t* w_pairs, int64_t tap_count,
                    const int32_t* taps, const int64_t* offsets, int ic0, int channels, int area, int64_t v0,
                    int64_t* sums, int64_t class_pixels) {
  constexpr int kChannels = 4;
  const int64_t run = pairs >= 256 ? 1 : 256 / pairs;
  __m512i wide[kChannels][Blocks][2];
  for (int c = 0; c < kChannels; ++c) {
    for (int b = 0; b < Blocks; ++b) wide[c][b][0] = wide[c][b][1] = _mm512_setzero_si512();
  }
  for (int64_t first = 0; first < tap_count; first += run) {
    __m512i sum[kChannels][Blocks];
    for (int c = 0; c < kChannels; ++c) {
      for (int b = 0; b < Blocks; ++b) sum[c][b] = _mm512_setzero_si512();
    }
    for (int64_t k = first; k < first + run && k < tap_count; ++k) {
      const int32_t* row = planes + offsets[k] + v0;
      for (int64_t q = 0; q < pairs; ++q) {
        __m512i a[Blocks];
        for (int b = 0; b < Blocks; ++b) a[b] = _mm512_loadu_si512(row + q * plane + 16 * b);
        for (int c = 0; c < kChannels; ++c) {
          const int ic = ic0 + (c < channels ? c : channels - 1);  // past the last: repeated, never stored
          const __m512i w = _mm512_set1_epi32(w_pairs[(int64_t{ic} * area + taps[k]) * pairs + q]);
          for (int b = 0; b < Blocks; ++b) sum[c][b] = _mm512_dpwssd_epi32(sum[c][b], a[b], w);
        }
      }
    }
    for (int c = 0; c < kChannels; ++c) {
      for (int b = 0; b < Blocks; ++b) {
        wide[c][b][0] = _mm512_add_epi64(wide[c][b][0], _mm512_cvtepi32_epi64(_mm512_castsi512_si256(sum[c][b])));
        wide[c][b][1] =
            _mm512_add_epi64(wide[c][b][1], _mm512_cvtepi32_epi64(_mm512_extracti64x4_epi64(sum[c][b], 1)));
      }
    }
  }
  for (int c = 0; c < channels && c < kChannels; ++c) {
    for (int b = 0; b < Blocks; ++b) {
      int64_t* out = sums + int64_t{ic0 + c} * class_pixels + v0 + 16 * b;
      _mm512_storeu_si512(out, wide[c][b][0]);
      _mm512_storeu_si512(out + 8, wide[c][b][1]);
    }
  }
}

void DirectInputGradient(const Stage& s, const int16_t* d, int count, int32_t* scratch, int64_t* dx,
                         const uint8_t* mask, uint64_t* masked_max) {
  const TransposedPlanes p = MakeTransposedPlanes(s);
  const int k = s.kernel, st = s.stride, area = k * k;
  const int64_t pairs = PairCount(s), pixels = s.out_pixels(), length = int64_t{count} * pixels;
  int32_t* planes = scratch;                                   // [pair][plane]
  int32_t* packing = planes + pairs * p.plane;                 // [in_c][tap][pair], if the stage has none
  int64_t* sums = reinterpret_cast<int64_t*>(packing + (int64_t{s.in_c} * area * pairs + 1) / 2 * 2);
  const int64_t class_sums = int64_t{s.in_c} * p.class_pixels;
  int64_t* offsets = sums + st * st * class_sums;                // of a class's taps
  int32_t* taps = reinterpret_cast<int32_t*>(offsets + area);  // a class's taps
  __m512i largest = _mm512_setzero_si512();                    // |dx| where the mask passes
  const int32_t* w_pairs = s.transposed_pairs.data();
  if (!HasTransposedPairs(s)) {  // a stage RefreshWeights has not seen
    PackTransposedPairs(s, packing);
    w_pairs = packing;
  }
  for (int j = 0; j < count; ++j) {
    std::memset(planes, 0, pairs * p.plane * 4);
    for (int64_t q = 0; q < pairs; ++q) {  // the sample's d rows, channel pairs interleaved
      const int16_t* even = d + 2 * q * length + int64_t{j} * pixels;
      const int16_t* odd = 2 * q + 1 < s.out_c ? even + length : nullptr;
      for (int oy = 0; oy < s.out_h; ++oy) {
        uint16_t* out = reinterpret_cast<uint16_t*>(planes + q * p.plane + int64_t{oy + p.top} * p.width + p.left);
        for (int ox = 0; ox < s.out_w; ox += 32) {
          const int n = s.out_w - ox < 32 ? s.out_w - ox : 32;
          PairWords(even + oy * s.out_w + ox, odd == nullptr ? nullptr : odd + oy * s.out_w + ox, n, n, out + 2 * ox);
        }
      }
    }
    int64_t* dxj = dx + int64_t{j} * s.in_count();
    for (int a = 0; a < st; ++a) {
      for (int b = 0; b < st; ++b) {
        const int class_h = (s.in_h - a + st - 1) / st, class_w = (s.in_w - b + st - 1) / st;
        if (class_h <= 0 || class_w <= 0) continue;
        int tap_count = 0;
        for (int ky = 0; ky < k; ++ky) {
          if ((a + s.padding - ky) % st != 0) continue;
          for (int kx = 0; kx < k; ++kx) {
            if ((b + s.padding - kx) % st != 0) continue;
            const int dy = (a + s.padding - ky) / st, dxo = (b + s.padding - kx) / st;  // exact: divisible
            taps[tap_count] = ky * k + kx;
            offsets[tap_count] = int64_t{p.top + dy} * p.width + p.left + dxo;
            ++tap_count;
          }
        }
        const int64_t virtual_pixels = int64_t{class_h} * p.width;
        const int64_t padded = (virtual_pixels + 15) / 16 * 16;
        int64_t* class_sum = sums + (a * st + b) * class_sums;
        if (tap_count == 0) {  // no tap reaches this class: its inputs get no error
          std::memset(class_sum, 0, class_sums * 8);
          continue;
        }
        for (int ic0 = 0; ic0 < s.in_c; ic0 += 4) {
          const int channels = s.in_c - ic0 < 4 ? s.in_c - ic0 : 4;
          int64_t v0 = 0;
          for (; v0 + 32 <= padded; v0 += 32) {
            TransposedTile<2>(planes, p.plane, pairs, w_pairs, tap_count, taps, offsets, ic0, channels, area, v0,
                              class_sum, p.class_pixels);
          }
          if (v0 < padded) {
            TransposedTile<1>(planes, p.plane, pairs, w_pairs, tap_count, taps, offsets, ic0, channels, area, v0,
                              class_sum, p.class_pixels);
          }
        }
      }
    }
    // The classes' inputs to their places in dx: a row of class (a, 0) interleaved with
    // the same row of class (a, 1) at stride 2, 8 of each at a time; with a mask, the
    // largest |dx| where it is nonzero on the way.
    const __m512i low_pairs = _mm512_setr_epi64(0, 8, 1, 9, 2, 10, 3, 11);
    const __m512i high_pairs = _mm512_setr_epi64(4, 12, 5, 13, 6, 14, 7, 15);
    auto put = [&](int64_t* to, int64_t i, int n, __m512i v) {  // n <= 8 values to to[i..]
      const __mmask8 lanes = static_cast<__mmask8>(n >= 8 ? 0xff : (1u << n) - 1);
      _mm512_mask_storeu_epi64(to + i, lanes, v);
      if (masked_max == nullptr) return;
      __mmask8 passes = lanes;
      if (mask != nullptr) {  // mask is laid out as dx
        passes &= _mm_test_epi8_mask(_mm_maskz_loadu_epi8(lanes, mask + (to + i - dx)), _mm_set1_epi8(-1));
      }
      largest = _mm512_mask_max_epu64(largest, passes, largest, _mm512_abs_epi64(v));
    };
    for (int ic = 0; ic < s.in_c; ++ic) {
      for (int iy = 0; iy < s.in_h; ++iy) {
        const int a = iy % st, u = iy / st;
        int64_t* to = dxj + (int64_t{ic} * s.in_h + iy) * s.in_w;
        const int64_t row = int64_t{ic} * p.class_pixels + int64_t{u} * p.width;
        const int64_t* even = sums + (a * st) * class_sums + row;
        if (st == 1) {
          for (int ix = 0; ix < s.in_w; ix += 8) {
            const int n = s.in_w - ix < 8 ? s.in_w - ix : 8;
            put(to, ix, n, _mm512_maskz_loadu_epi64(static_cast<__mmask8>((1u << n) - 1), even + ix));
          }
          continue;
        }
        const int64_t* odd = sums + (a * st + 1) * class_sums + row;
        for (int ix = 0; ix < s.in_w; ix += 16) {
          const int n = s.in_w - ix < 16 ? s.in_w - ix : 16;  // outputs, (n + 1) / 2 even ones
          const int v = ix / 2, even_count = (n + 1) / 2, odd_count = n / 2;
          const __m512i e = _mm512_maskz_loadu_epi64(static_cast<__mmask8>((1u << even_count) - 1), even + v);
          const __m512i o = _mm512_maskz_loadu_epi64(static_cast<__mmask8>((1u << odd_count) - 1), odd + v);
          put(to, ix, n, _mm512_permutex2var_epi64(e, low_pairs, o));
          if (n > 8) put(to, ix + 8, n - 8, _mm512_permutex2var_epi64(e, high_pairs, o));
        }
      }
    }
  }
  if (masked_max != nullptr) *masked_max = _mm512_reduce_max_epu64(largest);
}

// dcol [t][j] = sum_oc w[oc][t] d[oc][j] as a VNNI product over channel pairs: d
// interleaved as [pair][j][2] int16 and each weight pair broadcast as one word, so one
// vpdpwssd adds two channels' products for 16 j. Per lane that is 2 x 127 x 32767 <
// 2^23 per instruction, and CheckIntModel bounds out_c to 512, so int32 holds the sum;
// then each tap's row goes to dx as the loops do. `scratch` is laid out as
// InputGradientScratchAvx512 sizes it.
void InputGradientRows(const Stage& s, const int16_t* d, int count, int32_t* scratch, int64_t* dx) {
  constexpr int kTaps = kInputGradientTaps;
  const int taps = s.taps();
  const int64_t pairs = PairCount(s), length = int64_t{count} * s.out_pixels(), padded = PaddedLength(s, count);
  int32_t* dcol = scratch;                                           // [kTaps][padded]
  int32_t* d_pairs = dcol + kTaps * padded;                          // [pair][padded] words
  int32_t* w_pairs = d_pairs + pairs * padded;                       // [tap][pair] words
  for (int64_t i = 0; i < int64_t{count} * s.in_count(); ++i) dx[i] = 0;
  for (int64_t q = 0; q < pairs; ++q) {
    const int16_t* even = d + 2 * q * length;
    const int16_t* odd = 2 * q + 1 < s.out_c ? even + length : nullptr;
    uint16_t* out = reinterpret_cast<uint16_t*>(d_pairs + q * padded);
    for (int64_t j = 0; j < padded; j += 32) {
      PairWords(even + j, odd == nullptr ? nullptr : odd + j, length - j < 32 ? length - j : 32, 32, out + 2 * j);
    }
  }
  PackTransposedPairs(s, w_pairs);
  for (int t0 = 0; t0 < taps; t0 += kTaps) {
    const int tile_taps = taps - t0 < kTaps ? taps - t0 : kTaps;
    for (int64_t j = 0; j < padded; j += 32) {
      __m512i sum[kTaps][2];
      for (int tt = 0; tt < kTaps; ++tt) sum[tt][0] = sum[tt][1] = _mm512_setzero_si512();
      for (int64_t q = 0; q < pairs; ++q) {
        const __m512i a0 = _mm512_loadu_si512(d_pairs + q * padded + j);
        const __m512i a1 = _mm512_loadu_si512(d_pairs + q * padded + j + 16);
        for (int tt = 0; tt < kTaps; ++tt) {
          // Taps past the last repeat it: the same work, never scattered.
          const int t = t0 + (tt < tile_taps ? tt : tile_taps - 1);
          const __m512i w = _mm512_set1_epi32(w_pairs[t * pairs + q]);
          sum[tt][0] = _mm512_dpwssd_epi32(sum[tt][0], a0, w);
          sum[tt][1] = _mm512_dpwssd_epi32(sum[tt][1], a1, w);
        }
      }
      for (int tt = 0; tt < kTaps; ++tt) {
        _mm512_storeu_si512(dcol + tt * padded + j, sum[tt][0]);
        _mm512_storeu_si512(dcol + tt * padded + j + 16, sum[tt][1]);
      }
    }
    for (int tt = 0; tt < tile_taps; ++tt) ScatterTapRow(s, t0 + tt, dcol + tt * padded, count, dx);
  }
}

}  // namespace

int64_t InputGradientScratchAvx512(const Stage& s, int count) {
  const int64_t pairs = PairCount(s), padded = PaddedLength(s, count);
  const int64_t rows = (kInputGradientTaps + pairs) * padded + int64_t{s.taps()} * pairs;
  if (!DirectTransposedShape(s)) return rows;
  const int64_t direct = DirectInputGradientScratch(s);
  return rows > direct ? rows : direct;
}

void InputGradientGroupAvx512(const Stage& s, const int16_t* d, int count, int32_t* scratch, int64_t* dx,
                              const uint8_t* mask, uint64_t* masked_max) {
  if (DirectTransposedShape(s)) return DirectInputGradient(s, d, count, scratch, dx, mask, masked_max);
  InputGradientRows(s, d, count, scratch, dx);
  if (masked_max != nullptr) *masked_max = MaskedMaxAbsLoops(dx, mask, count * s.in_count());
}


namespace {

// The 16 lane sums of 16 vectors at once, lane k holding vector k's: pairs of vectors
// interleaved and added until each lane holds one vector's total (45 instructions where
// 16 SumLanes64 take about 130). The sums must fit int32.
__m512i SumLanesOf16(const __m512i (&v)[16]) {
  __m512i pairs[8], quads[4];
  for (int k = 0; k < 8; ++k) {  // per 128-bit lane: v2k', v2k+1', v2k'', v2k+1''
    pairs[k] = _mm512_add_epi32(_mm512_unpacklo_epi32(v[2 * k], v[2 * k + 1]),
                                _mm512_unpackhi_epi32(v[2 * k], v[2 * k + 1]));
  }
  for (int k = 0; k < 4; ++k) {  // per 128-bit lane: the lane's sums of vectors 4k..4k+3
    quads[k] = _mm512_add_epi32(_mm512_unpacklo_epi64(pairs[2 * k], pairs[2 * k + 1]),
                                _mm512_unpackhi_epi64(pairs[2 * k], pairs[2 * k + 1]));
  }
  auto fold = [](__m512i a, __m512i b) {  // [a.L0 + a.L1, a.L2 + a.L3, b.L0 + b.L1, b.L2 + b.L3]
    return _mm512_add_epi32(_mm512_shuffle_i32x4(a, b, _MM_SHUFFLE(2, 0, 2, 0)),
                            _mm512_shuffle_i32x4(a, b, _MM_SHUFFLE(3, 1, 3, 1)));
  };
  return fold(fold(quads[0], quads[1]), fold(quads[2], quads[3]));
}

}  // namespace

// g [oc][t] += sum_j d[oc][j] col[t][j] in tiles of 4 channels x 4 taps: per 32 j, 4
// loads of d, 4 of col (widened to int16) and 16 vpdpwssd. A lane adds two products
// below 2^23 per instruction. Rows of up to kShortRow (most of Frontnet's, in sample
// groups of about 256) are summed across lanes all 16 at once: 8 instructions a lane
// keep the 16-lane sum below 2^31. Longer rows go in chunks of 4096 j (128
// instructions a lane, below 2^31), each summed lane by lane into int64.
void WeightGradientRowsAvx512(const int16_t* d, const uint8_t* col, int out_c, int taps, int64_t length, int64_t* g) {
  constexpr int kRows = 4;
  constexpr int64_t kShortChunk = 8 * 32, kShortRow = 2 * kShortChunk, kLongChunk = 128 * 32;
  const bool short_row = length <= kShortRow;
  const int64_t chunk = short_row ? kShortChunk : kLongChunk;
  for (int oc0 = 0; oc0 < out_c; oc0 += kRows) {
    const int channels = out_c - oc0 < kRows ? out_c - oc0 : kRows;
    const int16_t* d_row[kRows];
    for (int r = 0; r < kRows; ++r) d_row[r] = d + (oc0 + (r < channels ? r : channels - 1)) * length;
    for (int t0 = 0; t0 < taps; t0 += kRows) {
      const int tile_taps = taps - t0 < kRows ? taps - t0 : kRows;
      const uint8_t* c_row[kRows];
      for (int q = 0; q < kRows; ++q) c_row[q] = col + (t0 + (q < tile_taps ? q : tile_taps - 1)) * length;
      alignas(64) int64_t total[kRows * kRows] = {};  // [r][q]
      for (int64_t begin = 0; begin < length; begin += chunk) {
        const int64_t end = length - begin < chunk ? length : begin + chunk;
        __m512i sum[kRows * kRows];
        for (int k = 0; k < kRows * kRows; ++k) sum[k] = _mm512_setzero_si512();
        for (int64_t j = begin; j < end; j += 32) {
          const __mmask32 mask = FirstLanes32(end - j);
          __m512i a[kRows], b[kRows];
          for (int r = 0; r < kRows; ++r) a[r] = _mm512_maskz_loadu_epi16(mask, d_row[r] + j);
          for (int q = 0; q < kRows; ++q) b[q] = _mm512_cvtepu8_epi16(_mm256_maskz_loadu_epi8(mask, c_row[q] + j));
          for (int r = 0; r < kRows; ++r) {
            for (int q = 0; q < kRows; ++q) sum[r * kRows + q] = _mm512_dpwssd_epi32(sum[r * kRows + q], a[r], b[q]);
          }
        }
        if (short_row) {
          const __m512i sums = SumLanesOf16(sum);
          __m512i* wide = reinterpret_cast<__m512i*>(total);
          wide[0] = _mm512_add_epi64(wide[0], _mm512_cvtepi32_epi64(_mm512_castsi512_si256(sums)));
          wide[1] = _mm512_add_epi64(wide[1], _mm512_cvtepi32_epi64(_mm512_extracti64x4_epi64(sums, 1)));
        } else {
          for (int k = 0; k < kRows * kRows; ++k) total[k] += SumLanes64(sum[k]);
        }
      }
      for (int r = 0; r < channels; ++r) {
        for (int q = 0; q < tile_taps; ++q) g[(oc0 + r) * int64_t{taps} + t0 + q] += total[r * kRows + q];
      }
    }
  }
}

namespace {

// RequantizeConvLoops 16 outputs at a time, as two vectors of 8 int64: the product by
// the multiplier with vpmuldq (both are int32), each RoundShift as a left shift by
// max(-s, 0), the half, an arithmetic right shift by max(s, 0); ReLU and the upper
// clamp as max and unsigned saturation to bytes. With `positive`, also the lanes whose
// value before the second rounding is above 0 (RequantizeConv's relu_pass).
class Requantizer16 {
 public:
  Requantizer16(const Stage& s, int in_exp)
      : first_(Make(s.offset_exp - (in_exp - s.scale_shift))), second_(Make(s.out_exp - s.offset_exp)) {}
  void SetChannel(const Stage& s, int c) {
    m_ = _mm512_set1_epi64(s.multiplier[c]);
    b_ = _mm512_set1_epi64(s.offset[c]);
  }
  // 16 int32 accumulators of the channel -> 16 uint8 outputs.
  __m128i operator()(__m512i acc, __mmask16* positive = nullptr) const {
    __m128i bytes[2];
    __mmask8 above[2];
    for (int half = 0; half < 2; ++half) {
      const __m256i eight = half == 0 ? _mm512_castsi512_si256(acc) : _mm512_extracti64x4_epi64(acc, 1);
      const __m512i at_offset = _mm512_add_epi64(Apply(_mm512_mul_epi32(_mm512_cvtepi32_epi64(eight), m_), first_), b_);
      above[half] = _mm512_cmpgt_epi64_mask(at_offset, _mm512_setzero_si512());
      const __m512i v = Apply(at_offset, second_);
      bytes[half] = _mm512_cvtusepi64_epi8(_mm512_max_epi64(v, _mm512_setzero_si512()));
    }
    if (positive != nullptr) *positive = static_cast<__mmask16>(above[0] | (unsigned{above[1]} << 8));
    return _mm_unpacklo_epi64(bytes[0], bytes[1]);
  }
  // RequantizeConv's relu_pass of 16 outputs: max(y, 1 where positive).
  static __m128i ReluPass(__m128i y, __mmask16 positive) {
    return _mm_max_epu8(y, _mm_maskz_mov_epi8(positive, _mm_set1_epi8(1)));
  }

 private:
  struct Shift {
    __m128i left, right;
    __m512i half;
  };
  static Shift Make(int shift) {
    Shift v;
    v.left = _mm_cvtsi32_si128(shift < 0 ? -shift : 0);
    v.right = _mm_cvtsi32_si128(shift > 0 ? shift : 0);
    v.half = _mm512_set1_epi64(shift > 0 ? int64_t{1} << (shift - 1) : 0);
    return v;
  }
  static __m512i Apply(__m512i v, const Shift& shift) {
    return _mm512_sra_epi64(_mm512_add_epi64(_mm512_sll_epi64(v, shift.left), shift.half), shift.right);
  }
  Shift first_, second_;
  __m512i m_ = _mm512_setzero_si512(), b_ = _mm512_setzero_si512();
};

}  // namespace

void RequantizeConvAvx512(const Stage& s, const int32_t* acc, int in_exp, uint8_t* y, uint8_t* relu_pass) {
  Requantizer16 requantize(s, in_exp);
  const int pixels = s.out_pixels();
  for (int c = 0; c < s.out_c; ++c) {
    requantize.SetChannel(s, c);
    const int32_t* in = acc + int64_t{c} * pixels;
    uint8_t* out = y + int64_t{c} * pixels;
    for (int p = 0; p < pixels; p += 16) {
      const __mmask16 lanes = FirstLanes16(pixels - p);
      __mmask16 positive;
      const __m128i bytes = requantize(_mm512_maskz_loadu_epi32(lanes, in + p), &positive);
      _mm_mask_storeu_epi8(out + p, lanes, bytes);
      if (relu_pass != nullptr) {
        _mm_mask_storeu_epi8(relu_pass + int64_t{c} * pixels + p, lanes, Requantizer16::ReluPass(bytes, positive));
      }
    }
  }
}

// SquareRootBits for 32 values at a time, four vectors interleaved so that the
// multiply-compare-select chain of one hides behind the others. t < 2^32, so the
// square is vpmuludq's 32 x 32 -> 64-bit product.
void SquareRootsAvx512(const uint64_t* v, int64_t n, uint64_t* root) {
  constexpr int kVectors = 4;
  for (int64_t i = 0; i < n; i += 8 * kVectors) {
    __m512i x[kVectors], r[kVectors];
    __mmask8 lanes[kVectors];
    for (int k = 0; k < kVectors; ++k) {
      const int64_t remaining = n - i - 8 * k;
      lanes[k] = remaining >= 8 ? __mmask8{0xff} : (remaining <= 0 ? __mmask8{0} : __mmask8((1u << remaining) - 1));
      x[k] = _mm512_maskz_loadu_epi64(lanes[k], v + i + 8 * k);
      r[k] = _mm512_setzero_si512();
    }
    for (int b = 31; b >= 0; --b) {
      const __m512i bit = _mm512_set1_epi64(int64_t{1} << b);
      for (int k = 0; k < kVectors; ++k) {
        const __m512i t = _mm512_or_si512(r[k], bit);
        r[k] = _mm512_mask_mov_epi64(r[k], _mm512_cmple_epu64_mask(_mm512_mul_epu32(t, t), x[k]), t);
      }
    }
    for (int k = 0; k < kVectors; ++k) _mm512_mask_storeu_epi64(root + i + 8 * k, lanes[k], r[k]);
  }
}

// 2x2 windows with stride 2, 32 at a time: each row's even and odd bytes taken apart
// (the low and high bytes of its 16-bit words) and compared in window order, a later
// tap taking the window only if strictly larger. Other pools: the loops.
void MaxPoolForwardAvx512(const Stage& s, const uint8_t* x, uint8_t* y, uint8_t* argmax) {
  if (s.kernel != 2 || s.stride != 2) return MaxPoolForwardLoops(s, x, y, argmax);
  const int out_w = s.out_w;
  for (int c = 0; c < s.out_c; ++c) {
    for (int oy = 0; oy < s.out_h; ++oy) {
      const uint8_t* top = x + (int64_t{c} * s.in_h + 2 * oy) * s.in_w;
      const uint8_t* bottom = top + s.in_w;
      const int64_t o = (int64_t{c} * s.out_h + oy) * out_w;
      for (int ox = 0; ox < out_w; ox += 32) {
        const int count = out_w - ox < 32 ? out_w - ox : 32;
        const __mmask64 read = count == 32 ? ~__mmask64{0} : (__mmask64{1} << (2 * count)) - 1;
        const __m512i words[2] = {_mm512_maskz_loadu_epi8(read, top + 2 * ox),
                                  _mm512_maskz_loadu_epi8(read, bottom + 2 * ox)};
        __m256i taps[4];  // window order: (0, 0), (0, 1), (1, 0), (1, 1)
        for (int row = 0; row < 2; ++row) {
          taps[2 * row] = _mm512_cvtepi16_epi8(words[row]);
          taps[2 * row + 1] = _mm512_cvtepi16_epi8(_mm512_srli_epi16(words[row], 8));
        }
        __m256i best = taps[0], index = _mm256_setzero_si256();
        for (int t = 1; t < 4; ++t) {
          const __mmask32 larger = _mm256_cmpgt_epu8_mask(taps[t], best);
          best = _mm256_mask_mov_epi8(best, larger, taps[t]);
          index = _mm256_mask_mov_epi8(index, larger, _mm256_set1_epi8(static_cast<char>(t)));
        }
        const __mmask32 lanes = count == 32 ? ~__mmask32{0} : (__mmask32{1} << count) - 1;
        _mm256_mask_storeu_epi8(y + o + ox, lanes, best);
        if (argmax != nullptr) _mm256_mask_storeu_epi8(argmax + o + ox, lanes, index);
      }
    }
  }
}

uint64_t MaskedMaxAbsAvx512(const int64_t* error, const uint8_t* y, int64_t length) {
  return MaskedMaxAbsLoops(error, y, length);
}

ErrorRowSums RoundErrorRowAvx512(const int64_t* error, const uint8_t* y, int64_t length, int shift, int16_t* e16) {
  return RoundErrorRowLoops(error, y, length, shift, e16);
}

void ScaleErrorRowAvx512(const int16_t* e16, int64_t m, int shift, int64_t length, int16_t* d16) {
  ScaleErrorRowLoops(e16, m, shift, length, d16);
}

namespace {

// UnpoolRow2x2Loops 16 windows at a time: each window's value goes to one of the 4
// halves of its two 32-bit words (top row, bottom row) by the argmax's mask.
void UnpoolRow2x2(const int16_t* d, const uint8_t* a, int16_t* top, int16_t* bottom, int n) {
  for (int ox = 0; ox < n; ox += 16) {
    const __mmask16 lanes = FirstLanes16(n - ox);
    const __m512i v = _mm512_cvtepu16_epi32(_mm256_maskz_loadu_epi16(lanes, d + ox));
    const __m512i where = _mm512_cvtepu8_epi32(_mm_maskz_loadu_epi8(lanes, a + ox));
    auto at = [&](int tap) { return _mm512_cmpeq_epi32_mask(where, _mm512_set1_epi32(tap)); };
    const __m512i up = _mm512_or_si512(_mm512_maskz_mov_epi32(at(0), v), _mm512_maskz_slli_epi32(at(1), v, 16));
    const __m512i down = _mm512_or_si512(_mm512_maskz_mov_epi32(at(2), v), _mm512_maskz_slli_epi32(at(3), v, 16));
    _mm512_mask_storeu_epi32(top + 2 * ox, lanes, up);
    _mm512_mask_storeu_epi32(bottom + 2 * ox, lanes, down);
  }
}

}  // namespace

void MaxPoolUnpoolAvx512(const Stage& s, const int16_t* dy, const uint8_t* argmax, int16_t* dx) {
  MaxPoolUnpoolRows(s, dy, argmax, dx, UnpoolRow2x2);
}

namespace {

// The sums for `channels` (<= 8) output channels from `first` and 16 * Blocks pixels
// from p0: for each of `steps` reduction steps (a group of 4 taps or 4 input channels),
// 16 words of 4 input bytes per block from packed + offset[step] + p, a weight word
// per channel broadcast from w4 [channel][step], one vpdpbusd per channel and block.
// Each load is shared by every channel. The sums go to store(channel, p, lanes, sums)
// with the mask of the pixels below `pixels`.
template <int Blocks, typename Store>
void VnniTile(const int32_t* packed, const int64_t* offset, int64_t steps, const int32_t* w4, int first,
              int channels, int64_t p0, int64_t pixels, Store&& store) {
  constexpr int kChannels = 8;
  __m512i sum[kChannels][Blocks];
  for (int c = 0; c < kChannels; ++c) {
    for (int b = 0; b < Blocks; ++b) sum[c][b] = _mm512_setzero_si512();
  }
  for (int64_t k = 0; k < steps; ++k) {
    __m512i a[Blocks];
    for (int b = 0; b < Blocks; ++b) a[b] = _mm512_loadu_si512(packed + offset[k] + p0 + 16 * b);
    for (int c = 0; c < kChannels; ++c) {
      // Channels past `channels` repeat the last one: the same work, never stored.
      const __m512i w = _mm512_set1_epi32(w4[(first + (c < channels ? c : channels - 1)) * steps + k]);
      for (int b = 0; b < Blocks; ++b) sum[c][b] = _mm512_dpbusd_epi32(sum[c][b], a[b], w);
    }
  }
  for (int c = 0; c < channels && c < kChannels; ++c) {
    for (int b = 0; b < Blocks; ++b) {
      const int64_t p = p0 + 16 * b;
      store(first + c, p, FirstLanes16(pixels - p), sum[c][b]);
    }
  }
}

// Every tile of a conv stage: channels in eights, pixels (of `padded`, a multiple of
// 16) in pairs of blocks and a last single one.
template <typename Store>
void VnniTiles(const Stage& s, const int32_t* packed, const int64_t* offset, int64_t steps, const int32_t* w4,
               int64_t pixels, int64_t padded, Store&& store) {
  for (int oc = 0; oc < s.out_c; oc += 8) {
    const int channels = s.out_c - oc < 8 ? s.out_c - oc : 8;
    int64_t p0 = 0;
    for (; p0 + 32 <= padded; p0 += 32) VnniTile<2>(packed, offset, steps, w4, oc, channels, p0, pixels, store);
    if (p0 < padded) VnniTile<1>(packed, offset, steps, w4, oc, channels, p0, pixels, store);
  }
}

// Through im2col: the packed copy [tap group of 4][pixel, padded to 16] of words, the
// weight words [out_c][tap group], then the tiles.
template <typename Store>
void VnniIm2ColConv(const Stage& s, const uint8_t* x, uint8_t* scratch, Store&& store) {
  const int taps = s.taps(), pixels = s.out_pixels();
  const int64_t groups = Groups(s), padded = PaddedPixels(s);
  int32_t* packing = reinterpret_cast<int32_t*>(scratch);  // [out_c][group], if the stage has no words
  int64_t* offset = reinterpret_cast<int64_t*>(packing + (int64_t{s.out_c} * groups + 1) / 2 * 2);  // [group]
  uint8_t* col = reinterpret_cast<uint8_t*>(offset + groups);
  uint8_t* packed = col + (int64_t{taps} * pixels + 63) / 64 * 64;  // [group][pixel, padded to 16][4 taps]
  Im2ColVector(s, x, col);
  // Four tap rows interleaved into words, 16 pixels at a time; taps past the last and
  // pixels past the row are zero.
  const __m128i zero = _mm_setzero_si128();
  for (int64_t g = 0; g < groups; ++g) {
    for (int64_t p = 0; p < padded; p += 16) {
      const __mmask16 mask = FirstLanes16(pixels - p);
      __m128i r[4];
      for (int j = 0; j < 4; ++j) {
        const int64_t t = 4 * g + j;
        r[j] = t < taps ? _mm_maskz_loadu_epi8(mask, col + t * pixels + p) : zero;
      }
      _mm512_storeu_si512(packed + (g * padded + p) * 4, QuadWords(r));
    }
  }
  const int32_t* w4 = s.weight_words.data();
  if (!HasWeightWords(s)) {  // a stage (or shape) RefreshWeights did not pack them for
    PackWeightWords(s, packing);
    w4 = packing;
  }
  for (int64_t g = 0; g < groups; ++g) offset[g] = g * padded;
  VnniTiles(s, reinterpret_cast<const int32_t*>(packed), offset, groups, w4, pixels, padded, store);
}

// The direct conv's layout for a stage with in_c a multiple of 4 and stride 1 or 2: the
// zero-padded input as words of 4 channels, split by stride into s x s phase planes per
// channel group ([group][row phase][column phase][row][column], each plane `plane`
// words), so that every tap reads the outputs' inputs as one run of words: output
// (oy, ox), computed at virtual pixel oy * width + ox, reads for tap (ky, kx) word
// (oy + ky / s) * width + ox + kx / s of plane (ky % s, kx % s). Columns ox >= out_w of
// the virtual rows are computed and dropped.
struct PhasePlanes {
  int stride = 1, rows = 0, width = 0;  // per plane
  int64_t plane = 0;                    // words, with room for the last tiles' reads
  int64_t virtual_pixels = 0, padded = 0;
};

PhasePlanes MakePhasePlanes(const Stage& s) {
  PhasePlanes p;
  p.stride = s.stride;
  p.rows = (s.in_h + 2 * s.padding + s.stride - 1) / s.stride;
  p.width = (s.in_w + 2 * s.padding + s.stride - 1) / s.stride;
  p.virtual_pixels = int64_t{s.out_h} * p.width;
  p.padded = (p.virtual_pixels + 15) / 16 * 16;
  const int64_t reach = int64_t{(s.kernel - 1) / s.stride} * p.width + (s.kernel - 1) / s.stride;
  const int64_t area = int64_t{p.rows} * p.width;
  p.plane = area > p.padded + reach ? area : p.padded + reach;
  return p;
}

// The scratch of DirectVnniConv: the planes, the step offsets, weight words if the stage
// has none, the virtual output rows.
int64_t DirectVnniScratchBytes(const Stage& s) {
  const PhasePlanes p = MakePhasePlanes(s);
  const int64_t planes = int64_t{s.in_c / 4} * p.stride * p.stride;
  const int64_t steps = int64_t{s.kernel} * s.kernel * (s.in_c / 4);
  return (planes * p.plane + 1) * 4 + steps * 8 + int64_t{s.out_c} * steps * 4 + 2 * int64_t{s.out_c} * p.padded;
}

// y [out_c][out_pixels] uint8 of a DirectConvShape stage, requantised in registers
// (and relu_pass, when not null).
void DirectVnniConv(const Stage& s, const uint8_t* x, int in_exp, uint8_t* scratch, uint8_t* y, uint8_t* relu_pass) {
  const PhasePlanes p = MakePhasePlanes(s);
  const int groups = s.in_c / 4, stride = p.stride, area = s.kernel * s.kernel;
  const int64_t steps = int64_t{area} * groups, planes = int64_t{groups} * stride * stride;
  int32_t* words = reinterpret_cast<int32_t*>(scratch);  // the planes
  int64_t* offset = reinterpret_cast<int64_t*>(words + (planes * p.plane + 1) / 2 * 2);  // [step]
  int32_t* packing = reinterpret_cast<int32_t*>(offset + steps);                          // [out_c][step]
  uint8_t* rows = reinterpret_cast<uint8_t*>(packing + int64_t{s.out_c} * steps);  // [out_c][virtual pixel]
  uint8_t* pass_rows = rows + int64_t{s.out_c} * p.padded;                           // relu_pass, the same
  std::memset(words, 0, planes * p.plane * 4);
  // Each input row: 16 pixels of 4 channels interleaved into words, then each word to
  // its column phase.
  const __m512i by_parity = _mm512_setr_epi32(0, 2, 4, 6, 8, 10, 12, 14, 1, 3, 5, 7, 9, 11, 13, 15);
  for (int g = 0; g < groups; ++g) {
    for (int iy = 0; iy < s.in_h; ++iy) {
      const int row = iy + s.padding;
      int32_t* plane_row =  // column phase 0
          words + (int64_t{g} * stride + row % stride) * stride * p.plane + int64_t{row / stride} * p.width;
      for (int ix = 0; ix < s.in_w; ix += 16) {
        const int count = s.in_w - ix < 16 ? s.in_w - ix : 16;
        const __mmask16 lanes = FirstLanes16(count);
        __m128i r[4];
        for (int j = 0; j < 4; ++j) {
          r[j] = _mm_maskz_loadu_epi8(lanes, x + (int64_t{4 * g + j} * s.in_h + iy) * s.in_w + ix);
        }
        const __m512i pixels16 = QuadWords(r);
        const int column = ix + s.padding;  // lane 0's column in the padded row
        if (stride == 1) {
          _mm512_mask_storeu_epi32(plane_row + column, lanes, pixels16);
          continue;
        }
        // Lanes q, q + 2, ...: padded columns column + q, column + q + 2, ..., all of
        // one phase, at consecutive plane columns from (column + q) / 2.
        const __m512i split = _mm512_permutexvar_epi32(by_parity, pixels16);
        for (int q = 0; q < 2; ++q) {
          const int n = (count - q + 1) / 2;
          if (n <= 0) continue;
          const __m256i half = q == 0 ? _mm512_castsi512_si256(split) : _mm512_extracti64x4_epi64(split, 1);
          _mm256_mask_storeu_epi32(plane_row + ((column + q) % 2) * p.plane + (column + q) / 2,
                                   static_cast<__mmask8>((1u << n) - 1), half);
        }
      }
    }
  }
  for (int ky = 0; ky < s.kernel; ++ky) {
    for (int kx = 0; kx < s.kernel; ++kx) {
      for (int g = 0; g < groups; ++g) {
        const int64_t plane_index = (int64_t{g} * stride + ky % stride) * stride + kx % stride;
        offset[(int64_t{ky} * s.kernel + kx) * groups + g] =
            plane_index * p.plane + int64_t{ky / stride} * p.width + kx / stride;
      }
    }
  }
  const int32_t* w4 = s.channel_words.data();
  if (!HasChannelWords(s)) {  // a stage RefreshWeights has not seen
    PackChannelWords(s, packing);
    w4 = packing;
  }
  Requantizer16 requantize(s, in_exp);
  int channel = -1;
  VnniTiles(s, words, offset, steps, w4, p.virtual_pixels, p.padded,
            [&](int c, int64_t v, __mmask16 lanes, __m512i sums) {
              if (c != channel) {
                requantize.SetChannel(s, c);
                channel = c;
              }
              __mmask16 positive;
              const __m128i bytes = requantize(sums, &positive);
              _mm_mask_storeu_epi8(rows + int64_t{c} * p.padded + v, lanes, bytes);
              if (relu_pass != nullptr) {
                _mm_mask_storeu_epi8(pass_rows + int64_t{c} * p.padded + v, lanes,
                                     Requantizer16::ReluPass(bytes, positive));
              }
            });
  for (int c = 0; c < s.out_c; ++c) {  // each virtual row's first out_w columns
    for (int oy = 0; oy < s.out_h; ++oy) {
      const int64_t to = (int64_t{c} * s.out_h + oy) * s.out_w, from = int64_t{c} * p.padded + int64_t{oy} * p.width;
      std::memcpy(y + to, rows + from, s.out_w);
      if (relu_pass != nullptr) std::memcpy(relu_pass + to, pass_rows + from, s.out_w);
    }
  }
}


}  // namespace

int64_t VnniScratchBytesAvx512(const Stage& s) {
  const int64_t groups = Groups(s), padded = PaddedPixels(s);
  const int64_t im2col = (int64_t{s.out_c} * groups + 1) / 2 * 8 + groups * 8 +
                         (int64_t{s.taps()} * s.out_pixels() + 63) / 64 * 64 + groups * padded * 4;
  if (!DirectConvShape(s)) return im2col;
  const int64_t direct = DirectVnniScratchBytes(s);
  return im2col > direct ? im2col : direct;
}

void ForwardAccumulateVnni(const Stage& s, const uint8_t* x, uint8_t* scratch, int32_t* acc) {
  const int pixels = s.out_pixels();
  VnniIm2ColConv(s, x, scratch, [&](int c, int64_t p, __mmask16 lanes, __m512i sums) {
    _mm512_mask_storeu_epi32(acc + int64_t{c} * pixels + p, lanes, sums);
  });
}

// ForwardAccumulateVnni then RequantizeConvAvx512, the accumulators requantised in
// registers: no int32 output round trip through memory.
void ForwardConvVnni(const Stage& s, const uint8_t* x, int in_exp, uint8_t* scratch, uint8_t* y, uint8_t* relu_pass) {
  if (DirectConvShape(s)) return DirectVnniConv(s, x, in_exp, scratch, y, relu_pass);
  const int pixels = s.out_pixels();
  Requantizer16 requantize(s, in_exp);
  int channel = -1;
  VnniIm2ColConv(s, x, scratch, [&](int c, int64_t p, __mmask16 lanes, __m512i sums) {
    if (c != channel) {
      requantize.SetChannel(s, c);
      channel = c;
    }
    __mmask16 positive;
    const __m128i bytes = requantize(sums, &positive);
    _mm_mask_storeu_epi8(y + int64_t{c} * pixels + p, lanes, bytes);
    if (relu_pass != nullptr) {
      _mm_mask_storeu_epi8(relu_pass + int64_t{c} * pixels + p, lanes, Requantizer16::ReluPass(bytes, positive));
    }
  });
}

void AdamMomentsAvx512(const int64_t* g, int64_t n, int g_shift, int64_t c1, int64_t c2, int root_shift, int64_t* m,
                       int64_t* v, uint64_t* root_input) {
  AdamMomentsLoops(g, n, g_shift, c1, c2, root_shift, m, v, root_input);  // the compiler's vectors
}

}  // namespace nanotune::quant
