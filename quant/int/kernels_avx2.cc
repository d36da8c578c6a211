// The integer kernels at AVX2 (quant/CMakeLists.txt sets the flags), hand-written for
// 256-bit registers: the conv and linear forward, the input and weight gradients,
// im2col's row copies, requantisation, 2x2 max pooling and unpooling, the error-row
// kernels and Adam's square roots; other shapes fall back to kernels_loops.h. AVX2 has
// no VNNI and no byte masks: the dot products are vpmaddwd on operands widened to
// int16 (vpmaddubsw would saturate its int16 pair sums and change the bits), and a
// row's last block is loaded through a zeroed copy where it would read past its buffer,
// and stored with vpmaskmovd or by bytes, so nothing outside a buffer is touched.
// Every kernel gives the baseline loops' bits: the sums are exact integers, only their
// order differs.
#include <immintrin.h>

#include <cstdint>
#include <cstring>

#include "quant/int/internal/kernels_isa.h"
#include "quant/int/internal/kernels_loops.h"

namespace nanotune::quant {
namespace {

// 16 bytes from p (16 int16 for Words16): plain inside a row; kTail for a row's last
// block, whose reads may run past its buffer's `end`: then the bytes before `end` are
// copied into zeros (the lanes past them are never used as data).
template <bool kTail>
__m128i Bytes16(const uint8_t* p, const uint8_t* end) {
  if (!kTail || end - p >= 16) return _mm_loadu_si128(reinterpret_cast<const __m128i*>(p));
  alignas(16) uint8_t tail[16] = {};
  std::memcpy(tail, p, end - p);
  return _mm_load_si128(reinterpret_cast<const __m128i*>(tail));
}

template <bool kTail>
__m256i Words16(const int16_t* p, const int16_t* end) {
  if (!kTail || end - p >= 16) return _mm256_loadu_si256(reinterpret_cast<const __m256i*>(p));
  alignas(32) int16_t tail[16] = {};
  std::memcpy(tail, p, (end - p) * 2);
  return _mm256_load_si256(reinterpret_cast<const __m256i*>(tail));
}

// The int32 lanes below n (n may be anything): a vpmaskmovd mask.
__m256i FirstLanes32(int64_t n) {
  const int32_t count = n > 8 ? 8 : (n < 0 ? 0 : static_cast<int32_t>(n));
  return _mm256_cmpgt_epi32(_mm256_set1_epi32(count), _mm256_setr_epi32(0, 1, 2, 3, 4, 5, 6, 7));
}

// out[i] = in[i] for i < n: 16 or 8 bytes at a time, the last copy overlapping the one
// before (the same bytes again) rather than a scalar tail, for rows as short as 8.
void CopyBytes(const uint8_t* in, uint8_t* out, int n) {
  if (n < 8) {
    for (int i = 0; i < n; ++i) out[i] = in[i];
  } else if (n < 16) {
    std::memcpy(out, in, 8);
    std::memcpy(out + n - 8, in + n - 8, 8);
  } else {
    for (int i = 0; i + 16 < n; i += 16) std::memcpy(out + i, in + i, 16);
    std::memcpy(out + n - 16, in + n - 16, 16);
  }
}

// out[i] = in[2 i] for i < n, 16 at a time: the low bytes of 16 16-bit words, packed.
// A vector reads in[2 i .. 2 i + 31], and may read no further than in[2 n - 2]: the
// last outputs go one by one.
void CopyEvenBytes(const uint8_t* in, uint8_t* out, int n) {
  const __m256i low_bytes = _mm256_set1_epi16(0x00ff);
  int i = 0;
  for (; i + 17 <= n; i += 16) {
    const __m256i words = _mm256_and_si256(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(in + 2 * i)), low_bytes);
    // packus works per 128-bit lane: qwords 0 and 2 hold the 16 bytes in order.
    const __m256i packed = _mm256_permute4x64_epi64(_mm256_packus_epi16(words, words), 0x08);
    _mm_storeu_si128(reinterpret_cast<__m128i*>(out + i), _mm256_castsi256_si128(packed));
  }
  for (; i < n; ++i) out[i] = in[2 * i];
}

void Im2ColVector(const Stage& s, const uint8_t* x, uint8_t* col) { Im2ColRows(s, x, col, CopyBytes, CopyEvenBytes); }

// int16 pair (low, high) as one int32, the operand vpmaddwd multiplies a pair by.
int32_t PairWord(int32_t low, int32_t high) {
  return static_cast<int32_t>((static_cast<uint32_t>(high) << 16) | static_cast<uint16_t>(low));
}

// Output channels of a conv forward tile, and tap pairs of one pass over the
// accumulators (the tile's weight words live on the stack: 6 x 512 x 4 bytes).
constexpr int kForwardChannels = 6;
constexpr int kForwardPairs = 512;

// acc rows of kForwardChannels channels (`channels` of them stored) for 16 pixels from
// p (kTail: fewer), from tap pairs [pair0, pair0 + pair_count): two col rows
// interleaved into (tap 2k, tap 2k + 1) int16 pairs, one vpmaddwd per channel and 8
// pixels, with the channel's weight pair broadcast. The first pass starts from 0,
// later ones from acc. int32 is exact: the loops' bound (65536 taps x 127 x 255 <
// 2^31) holds for the sum, and a vpmaddwd lane is at most 2 x 127 x 255.
template <bool kTail>
void ForwardBlock(const uint8_t* col, int taps, int pixels, int p, int64_t pair0, int64_t pair_count,
                  const int32_t* words, int channels, int32_t* acc) {
  const uint8_t* col_end = col + int64_t{taps} * pixels;
  // Masked moves only for the tail: vpmaskmovd stores are slow on some cores (AMD's).
  const __m256i low_lanes = FirstLanes32(pixels - p), high_lanes = FirstLanes32(pixels - p - 8);
  auto load = [&](const int32_t* from, __m256i lanes) {
    return kTail ? _mm256_maskload_epi32(from, lanes) : _mm256_loadu_si256(reinterpret_cast<const __m256i*>(from));
  };
  __m256i sum[kForwardChannels][2];
  for (int c = 0; c < kForwardChannels; ++c) {
    const int32_t* out = acc + int64_t{c < channels ? c : channels - 1} * pixels + p;
    sum[c][0] = pair0 == 0 ? _mm256_setzero_si256() : load(out, low_lanes);
    sum[c][1] = pair0 == 0 ? _mm256_setzero_si256() : load(out + 8, high_lanes);
  }
  for (int64_t k = 0; k < pair_count; ++k) {
    const int64_t t = 2 * (pair0 + k);
    const uint8_t* r0 = col + t * pixels + p;
    const uint8_t* r1 = t + 1 < taps ? r0 + pixels : r0;  // an odd last tap: its pair's high weight is 0
    const __m128i a = Bytes16<kTail>(r0, col_end), b = Bytes16<kTail>(r1, col_end);
    const __m256i low = _mm256_cvtepu8_epi16(_mm_unpacklo_epi8(a, b));  // pixels p .. p + 7
    const __m256i high = _mm256_cvtepu8_epi16(_mm_unpackhi_epi8(a, b));
    for (int c = 0; c < kForwardChannels; ++c) {
      const __m256i w = _mm256_set1_epi32(words[c * pair_count + k]);
      sum[c][0] = _mm256_add_epi32(sum[c][0], _mm256_madd_epi16(low, w));
      sum[c][1] = _mm256_add_epi32(sum[c][1], _mm256_madd_epi16(high, w));
    }
  }
  for (int c = 0; c < channels; ++c) {
    int32_t* out = acc + int64_t{c} * pixels + p;
    if (kTail) {
      _mm256_maskstore_epi32(out, low_lanes, sum[c][0]);
      _mm256_maskstore_epi32(out + 8, high_lanes, sum[c][1]);
    } else {
      _mm256_storeu_si256(reinterpret_cast<__m256i*>(out), sum[c][0]);
      _mm256_storeu_si256(reinterpret_cast<__m256i*>(out + 8), sum[c][1]);
    }
  }
}

void ForwardTile(const uint8_t* col, int taps, int pixels, int64_t pair0, int64_t pair_count, const int32_t* words,
                 int channels, int32_t* acc) {
  int p = 0;
  for (; p + 16 <= pixels; p += 16) ForwardBlock<false>(col, taps, pixels, p, pair0, pair_count, words, channels, acc);
  if (p < pixels) ForwardBlock<true>(col, taps, pixels, p, pair0, pair_count, words, channels, acc);
}

// A linear stage: acc[oc] = w[oc] . x, 16 products a vpmaddwd pair of lanes at a time,
// the rest one by one; the int32 lanes wrap only where the exact sum (the loops' int32)
// would not fit, which CheckIntModel rules out.
void LinearForward(const Stage& s, const uint8_t* x, int32_t* acc) {
  const int taps = s.taps();
  for (int oc = 0; oc < s.out_c; ++oc) {
    const int8_t* w = s.weight.data() + int64_t{oc} * taps;
    __m256i sum = _mm256_setzero_si256();
    int t = 0;
    for (; t + 16 <= taps; t += 16) {
      const __m256i w16 = _mm256_cvtepi8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(w + t)));
      const __m256i x16 = _mm256_cvtepu8_epi16(_mm_loadu_si128(reinterpret_cast<const __m128i*>(x + t)));
      sum = _mm256_add_epi32(sum, _mm256_madd_epi16(w16, x16));
    }
    __m128i half = _mm_add_epi32(_mm256_castsi256_si128(sum), _mm256_extracti128_si256(sum, 1));
    half = _mm_add_epi32(half, _mm_shuffle_epi32(half, _MM_SHUFFLE(1, 0, 3, 2)));
    half = _mm_add_epi32(half, _mm_shuffle_epi32(half, _MM_SHUFFLE(2, 3, 0, 1)));
    uint32_t total = static_cast<uint32_t>(_mm_cvtsi128_si32(half));  // unsigned: wraps as the lanes do
    for (; t < taps; ++t) total += static_cast<uint32_t>(int32_t{w[t]} * int32_t{x[t]});
    acc[oc] = static_cast<int32_t>(total);
  }
}

}  // namespace

void Im2ColAvx2(const Stage& s, const uint8_t* x, uint8_t* col) { Im2ColVector(s, x, col); }

// Conv stages: im2col, then tiles of 6 channels with their weight pairs packed on the
// stack, in passes of up to 1024 taps. `col` is the loops' scratch (taps x pixels).
void ForwardAccumulateAvx2(const Stage& s, const uint8_t* x, uint8_t* col, int32_t* acc) {
  if (s.kind == StageKind::kLinear) return LinearForward(s, x, acc);
  const int taps = s.taps(), pixels = s.out_pixels();
  const int64_t pairs = (taps + 1) / 2;
  Im2ColVector(s, x, col);
  int32_t words[kForwardChannels * kForwardPairs];
  for (int oc0 = 0; oc0 < s.out_c; oc0 += kForwardChannels) {
    const int channels = s.out_c - oc0 < kForwardChannels ? s.out_c - oc0 : kForwardChannels;
    for (int64_t pair0 = 0; pair0 < pairs; pair0 += kForwardPairs) {
      const int64_t count = pairs - pair0 < kForwardPairs ? pairs - pair0 : kForwardPairs;
      for (int c = 0; c < kForwardChannels; ++c) {  // channels past the last repeat it, never stored
        const int8_t* w = s.weight.data() + int64_t{oc0 + (c < channels ? c : channels - 1)} * taps;
        for (int64_t k = 0; k < count; ++k) {
          const int64_t t = 2 * (pair0 + k);
          words[c * count + k] = PairWord(w[t], t + 1 < taps ? w[t + 1] : 0);
        }
      }
      ForwardTile(col, taps, pixels, pair0, count, words, channels, acc + int64_t{oc0} * pixels);
    }
  }
}

namespace {

// Taps of W^T d one pass forms (their d loads and unpacks shared), the samples' pixels
// it holds at a time (on the stack, then scattered), and the most channel pairs its
// weight words hold (CheckIntModel bounds out_c to 512).
constexpr int kGradientTaps = 4;
constexpr int64_t kGradientChunk = 256;
constexpr int64_t kMaxPairs = 256;

// rows[tt][j .. j + 15] = sum_oc w[oc][tap tt] d[oc][j ..] for 16 j from `d` (row
// `length` apart): channel pairs interleaved into int16 pairs, one vpmaddwd per tap and
// 8 j with the pair's weights (`words` [tap][pair]). int32 is exact: a lane adds
// products below 127 x 32768, at most 512 of them (< 2^31).
template <bool kTail>
void TransposedBlock(const int16_t* d, const int16_t* d_end, int64_t length, int out_c,
                     const int32_t (&words)[kGradientTaps][kMaxPairs], int32_t (&rows)[kGradientTaps][kGradientChunk],
                     int64_t j) {
  __m256i sum[kGradientTaps][2];
  for (int tt = 0; tt < kGradientTaps; ++tt) sum[tt][0] = sum[tt][1] = _mm256_setzero_si256();
  for (int q = 0; 2 * q < out_c; ++q) {
    const int16_t* even = d + 2 * q * length;
    const int16_t* odd = even + length;
    const __m256i a = Words16<kTail>(even, d_end);
    const __m256i b = 2 * q + 1 < out_c ? Words16<kTail>(odd, d_end) : _mm256_setzero_si256();
    // Per 128-bit lane: j 0-3 (8-11) and 4-7 (12-15) as (channel 2q, 2q + 1) pairs.
    const __m256i low = _mm256_unpacklo_epi16(a, b), high = _mm256_unpackhi_epi16(a, b);
    for (int tt = 0; tt < kGradientTaps; ++tt) {
      const __m256i w = _mm256_set1_epi32(words[tt][q]);
      sum[tt][0] = _mm256_add_epi32(sum[tt][0], _mm256_madd_epi16(low, w));
      sum[tt][1] = _mm256_add_epi32(sum[tt][1], _mm256_madd_epi16(high, w));
    }
  }
  for (int tt = 0; tt < kGradientTaps; ++tt) {  // the lanes back in j order
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(&rows[tt][j]),
                        _mm256_permute2x128_si256(sum[tt][0], sum[tt][1], 0x20));
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(&rows[tt][j + 8]),
                        _mm256_permute2x128_si256(sum[tt][0], sum[tt][1], 0x31));
  }
}

// to[i] += from[i] for i < n, 4 at a time widened to int64.
void AddRow(int64_t* to, const int32_t* from, int n) {
  int i = 0;
  for (; i + 4 <= n; i += 4) {
    __m256i* out = reinterpret_cast<__m256i*>(to + i);
    const __m256i wide = _mm256_cvtepi32_epi64(_mm_loadu_si128(reinterpret_cast<const __m128i*>(from + i)));
    _mm256_storeu_si256(out, _mm256_add_epi64(_mm256_loadu_si256(out), wide));
  }
  for (; i < n; ++i) to[i] += from[i];
}

// to[2 i] += from[i] for i < n, 2 at a time (the odd places get 0 added); a vector
// writes to[2 i .. 2 i + 3], so only while those lie in the row's `room` values.
void AddRowEven(int64_t* to, const int32_t* from, int n, int room) {
  int i = 0;
  for (; i + 2 <= n && 2 * i + 4 <= room; i += 2) {
    __m256i* out = reinterpret_cast<__m256i*>(to + 2 * i);
    const __m128i two = _mm_loadl_epi64(reinterpret_cast<const __m128i*>(from + i));
    const __m256i wide = _mm256_cvtepi32_epi64(_mm_unpacklo_epi32(two, _mm_setzero_si128()));
    _mm256_storeu_si256(out, _mm256_add_epi64(_mm256_loadu_si256(out), wide));
  }
  for (; i < n; ++i) to[2 * i] += from[i];
}

// ScatterTapRow (kernels_loops.h) for the part [j0, j1) of tap t's row, held from v.
void ScatterTapRange(const Stage& s, int t, const int32_t* v, int64_t j0, int64_t j1, int64_t* dx) {
  const int64_t in_count = s.in_count();
  if (s.kind == StageKind::kLinear) {  // one "pixel" per sample
    for (int64_t j = j0; j < j1; ++j) dx[j * in_count + t] += v[j - j0];
    return;
  }
  const int k = s.kernel, stride = s.stride, out_w = s.out_w;
  const int ic = t / (k * k), ky = (t / k) % k, kx = t % k;
  const auto [shift, first, end] = InsideColumnsOf(s, kx);
  for (int64_t r = j0 / out_w; r * out_w < j1; ++r) {  // output rows of all samples
    const int64_t sample = r / s.out_h, row_j = r * out_w;
    const int iy = static_cast<int>(r % s.out_h) * stride - s.padding + ky;
    if (iy < 0 || iy >= s.in_h) continue;
    const int lo = j0 - row_j > first ? static_cast<int>(j0 - row_j) : first;
    const int hi = j1 - row_j < end ? static_cast<int>(j1 - row_j) : end;
    if (lo >= hi) continue;
    int64_t* dx_row = dx + sample * in_count + (int64_t{ic} * s.in_h + iy) * s.in_w + shift;
    const int32_t* from = v + (row_j + lo - j0);
    if (stride == 1) {
      AddRow(dx_row + lo, from, hi - lo);
    } else if (stride == 2) {
      AddRowEven(dx_row + 2 * lo, from, hi - lo, s.in_w - (2 * lo + shift));
    } else {
      for (int ox = lo; ox < hi; ++ox) dx_row[ox * stride] += from[ox - lo];
    }
  }
}

}  // namespace

// InputGradientGroupLoops in tiles of 4 taps x 256 j: TransposedBlock's sums, then each
// tap's part of the row scattered into dx (int64; the order of exact sums is free).
// Its scratch is on the stack; `dcol` serves only the loops, for over 512 channels.
void InputGradientGroupAvx2(const Stage& s, const int16_t* d, int count, int32_t* dcol, int64_t* dx,
                            const uint8_t* mask, uint64_t* masked_max) {
  const int taps = s.taps(), out_c = s.out_c;
  if ((out_c + 1) / 2 > kMaxPairs) {
    InputGradientGroupLoops(s, d, count, dcol, dx);
  } else {
    const int64_t length = int64_t{count} * s.out_pixels();
    const int16_t* d_end = d + out_c * length;
    std::memset(dx, 0, count * s.in_count() * sizeof(int64_t));
    int32_t words[kGradientTaps][kMaxPairs];
    alignas(32) int32_t rows[kGradientTaps][kGradientChunk];
    for (int t0 = 0; t0 < taps; t0 += kGradientTaps) {
      const int tile = taps - t0 < kGradientTaps ? taps - t0 : kGradientTaps;
      for (int tt = 0; tt < kGradientTaps; ++tt) {  // taps past the last repeat it, never scattered
        const int8_t* w = s.weight.data() + t0 + (tt < tile ? tt : tile - 1);
        for (int q = 0; 2 * q < out_c; ++q) {
          words[tt][q] = PairWord(w[int64_t{2 * q} * taps], 2 * q + 1 < out_c ? w[int64_t{2 * q + 1} * taps] : 0);
        }
      }
      for (int64_t j0 = 0; j0 < length; j0 += kGradientChunk) {
        const int64_t j1 = length - j0 < kGradientChunk ? length : j0 + kGradientChunk;
        int64_t j = 0;
        for (; j0 + j + 16 <= j1; j += 16) TransposedBlock<false>(d + j0 + j, d_end, length, out_c, words, rows, j);
        if (j0 + j < j1) TransposedBlock<true>(d + j0 + j, d_end, length, out_c, words, rows, j);
        for (int tt = 0; tt < tile; ++tt) ScatterTapRange(s, t0 + tt, rows[tt], j0, j1, dx);
      }
    }
  }
  if (masked_max != nullptr) *masked_max = MaskedMaxAbsAvx2(dx, mask, count * s.in_count());
}

namespace {

// Weight gradient tiles: 4 channels x 2 taps (8 accumulators, 4 d rows and a col row
// in registers), in chunks of 256 j. A vpmaddwd lane adds two products |d c| <= 32768
// x 255; over a chunk a lane takes 16 of them, so the 8 lanes of an accumulator sum
// to at most 8 x 16 x 2 x 32768 x 255 = 2139095040 < 2^31: each chunk's total is one
// exact int32, added into int64 as the loops add their partial sums.
constexpr int kGradientChannels = 4;
constexpr int64_t kWeightChunk = 256;

// The 8 lane sums of 8 vectors, lane k holding v[k]'s (the sums must fit int32).
__m256i SumLanesOf8(const __m256i (&v)[8]) {
  const __m256i a = _mm256_hadd_epi32(_mm256_hadd_epi32(v[0], v[1]), _mm256_hadd_epi32(v[2], v[3]));
  const __m256i b = _mm256_hadd_epi32(_mm256_hadd_epi32(v[4], v[5]), _mm256_hadd_epi32(v[6], v[7]));
  // a: per 128-bit lane the sums of that lane's elements of v[0..3]; b of v[4..7].
  return _mm256_add_epi32(_mm256_permute2x128_si256(a, b, 0x20), _mm256_permute2x128_si256(a, b, 0x31));
}

// sum[r * 2 + q] += d_row[r][j ..] x c_row[q][j ..] for the 16 j from j (kTail: the
// row's last, fewer: d's lanes past the row's end are zeroed, and so their products).
template <bool kTail>
void WeightGradientBlock(const int16_t* const (&d_row)[kGradientChannels], const uint8_t* const (&c_row)[2],
                         int64_t j, __m256i keep, const int16_t* d_end, const uint8_t* col_end, __m256i (&sum)[8]) {
  __m256i a[kGradientChannels];
  for (int r = 0; r < kGradientChannels; ++r) {
    a[r] = Words16<kTail>(d_row[r] + j, d_end);
    if (kTail) a[r] = _mm256_and_si256(a[r], keep);
  }
  for (int q = 0; q < 2; ++q) {
    const __m256i b = _mm256_cvtepu8_epi16(Bytes16<kTail>(c_row[q] + j, col_end));
    for (int r = 0; r < kGradientChannels; ++r) {
      sum[r * 2 + q] = _mm256_add_epi32(sum[r * 2 + q], _mm256_madd_epi16(a[r], b));
    }
  }
}

// total[r * 2 + q] = sum_j d_row[r][j] c_row[q][j] over j < length; rows end by `d_end`
// and `col_end` (their buffers), so the tail's loads stay inside them.
void WeightGradientTile(const int16_t* const (&d_row)[kGradientChannels], const uint8_t* const (&c_row)[2],
                        int64_t length, const int16_t* d_end, const uint8_t* col_end, int64_t (&total)[8]) {
  __m256i wide[2] = {_mm256_setzero_si256(), _mm256_setzero_si256()};
  const __m256i keep = _mm256_cmpgt_epi16(_mm256_set1_epi16(static_cast<int16_t>(length % 16)),
                                          _mm256_setr_epi16(0, 1, 2, 3, 4, 5, 6, 7, 8, 9, 10, 11, 12, 13, 14, 15));
  for (int64_t begin = 0; begin < length; begin += kWeightChunk) {
    const int64_t end = length - begin < kWeightChunk ? length : begin + kWeightChunk;
    __m256i sum[8];
    for (int k = 0; k < 8; ++k) sum[k] = _mm256_setzero_si256();
    int64_t j = begin;
    for (; j + 16 <= end; j += 16) WeightGradientBlock<false>(d_row, c_row, j, keep, d_end, col_end, sum);
    if (j < end) WeightGradientBlock<true>(d_row, c_row, j, keep, d_end, col_end, sum);  // the row's end
    const __m256i sums = SumLanesOf8(sum);
    wide[0] = _mm256_add_epi64(wide[0], _mm256_cvtepi32_epi64(_mm256_castsi256_si128(sums)));
    wide[1] = _mm256_add_epi64(wide[1], _mm256_cvtepi32_epi64(_mm256_extracti128_si256(sums, 1)));
  }
  _mm256_storeu_si256(reinterpret_cast<__m256i*>(total), wide[0]);
  _mm256_storeu_si256(reinterpret_cast<__m256i*>(total + 4), wide[1]);
}

}  // namespace

// g [oc][t] += the tiles' totals; channels and taps past the last repeat it (the same
// work, never added).
void WeightGradientRowsAvx2(const int16_t* d, const uint8_t* col, int out_c, int taps, int64_t length, int64_t* g) {
  if (length <= 0) return;
  const int16_t* d_end = d + out_c * length;
  const uint8_t* col_end = col + taps * length;
  for (int oc0 = 0; oc0 < out_c; oc0 += kGradientChannels) {
    const int channels = out_c - oc0 < kGradientChannels ? out_c - oc0 : kGradientChannels;
    const int16_t* d_row[kGradientChannels];
    for (int r = 0; r < kGradientChannels; ++r) d_row[r] = d + (oc0 + (r < channels ? r : channels - 1)) * length;
    for (int t0 = 0; t0 < taps; t0 += 2) {
      const int tile_taps = taps - t0 < 2 ? taps - t0 : 2;
      const uint8_t* c_row[2] = {col + t0 * length, col + (t0 + tile_taps - 1) * length};
      int64_t total[8];
      WeightGradientTile(d_row, c_row, length, d_end, col_end, total);
      for (int r = 0; r < channels; ++r) {
        for (int q = 0; q < tile_taps; ++q) g[(oc0 + r) * int64_t{taps} + t0 + q] += total[r * 2 + q];
      }
    }
  }
}

namespace {

// RoundShift by a shift fixed over a loop (LoopShift) on 4 int64: a left shift by
// max(-s, 0), the half, an arithmetic right shift by max(s, 0). AVX2 has no 64-bit
// arithmetic shift: for x < 0, x >> r is ~(~x >>> r), so both signs go through the
// logical shift of x ^ sign.
struct Shift4 {
  __m128i left, right;
  __m256i half;
};

Shift4 MakeShift4(int shift) {
  Shift4 v;
  v.left = _mm_cvtsi32_si128(shift < 0 ? -shift : 0);
  v.right = _mm_cvtsi32_si128(shift > 0 ? shift : 0);
  v.half = _mm256_set1_epi64x(shift > 0 ? int64_t{1} << (shift - 1) : 0);
  return v;
}

__m256i ApplyShift4(__m256i v, const Shift4& shift) {
  const __m256i x = _mm256_add_epi64(_mm256_sll_epi64(v, shift.left), shift.half);
  const __m256i sign = _mm256_cmpgt_epi64(_mm256_setzero_si256(), x);
  return _mm256_xor_si256(_mm256_srl_epi64(_mm256_xor_si256(x, sign), shift.right), sign);
}

// 4 int64 lanes (each in [0, 255], or 0 / 1) to 4 int32 in the low 128 bits.
__m128i LowWords(__m256i v) {
  return _mm256_castsi256_si128(_mm256_permutevar8x32_epi32(v, _mm256_setr_epi32(0, 2, 4, 6, 0, 2, 4, 6)));
}

// RequantizeConvLoops of 8 accumulators of one channel (m, b broadcast as int64): y as
// 8 bytes in the low half, and in *pass the relu_pass bytes. acc m is vpmuldq's 32 x 32
// -> 64-bit product (both are int32); the clamp to [0, 255] is done in int64 before
// narrowing, so no lane can wrap.
__m128i Requantize8(const int32_t* in, int64_t n, __m256i m, __m256i b, const Shift4& first, const Shift4& second,
                    __m128i* pass) {
  const __m256i acc = n >= 8 ? _mm256_loadu_si256(reinterpret_cast<const __m256i*>(in))
                             : _mm256_maskload_epi32(in, FirstLanes32(n));
  __m256i v[2], positive[2];
  for (int half = 0; half < 2; ++half) {
    const __m128i four = half == 0 ? _mm256_castsi256_si128(acc) : _mm256_extracti128_si256(acc, 1);
    const __m256i at_offset = _mm256_add_epi64(ApplyShift4(_mm256_mul_epi32(_mm256_cvtepi32_epi64(four), m), first), b);
    positive[half] = _mm256_and_si256(_mm256_cmpgt_epi64(at_offset, _mm256_setzero_si256()), _mm256_set1_epi64x(1));
    const __m256i r = ApplyShift4(at_offset, second);
    const __m256i above = _mm256_cmpgt_epi64(r, _mm256_set1_epi64x(255));
    v[half] = _mm256_blendv_epi8(_mm256_andnot_si256(_mm256_cmpgt_epi64(_mm256_setzero_si256(), r), r),
                                 _mm256_set1_epi64x(255), above);
  }
  const __m128i words = _mm_packus_epi32(LowWords(v[0]), LowWords(v[1]));
  const __m128i bytes = _mm_packus_epi16(words, words);
  const __m128i flags = _mm_packus_epi32(LowWords(positive[0]), LowWords(positive[1]));
  *pass = _mm_max_epu8(bytes, _mm_packus_epi16(flags, flags));
  return bytes;
}

// The first n (<= 8) bytes of the low half of v to out.
void StoreBytes8(uint8_t* out, __m128i v, int64_t n) {
  if (n >= 8) return _mm_storel_epi64(reinterpret_cast<__m128i*>(out), v);
  alignas(16) uint8_t bytes[16];
  _mm_store_si128(reinterpret_cast<__m128i*>(bytes), v);
  std::memcpy(out, bytes, n);
}

}  // namespace

void RequantizeConvAvx2(const Stage& s, const int32_t* acc, int in_exp, uint8_t* y, uint8_t* relu_pass) {
  const Shift4 first = MakeShift4(s.offset_exp - (in_exp - s.scale_shift));
  const Shift4 second = MakeShift4(s.out_exp - s.offset_exp);
  const int pixels = s.out_pixels();
  for (int c = 0; c < s.out_c; ++c) {
    const __m256i m = _mm256_set1_epi64x(s.multiplier[c]), b = _mm256_set1_epi64x(s.offset[c]);
    const int64_t row = int64_t{c} * pixels;
    for (int p = 0; p < pixels; p += 8) {
      __m128i pass;
      StoreBytes8(y + row + p, Requantize8(acc + row + p, pixels - p, m, b, first, second, &pass), pixels - p);
      if (relu_pass != nullptr) StoreBytes8(relu_pass + row + p, pass, pixels - p);
    }
  }
}

namespace {

// One 2x2 window of MaxPoolForwardRows: the first maximum in window order (a later
// tap takes it only if larger).
void PoolWindow(const uint8_t* top, const uint8_t* bottom, uint8_t* best, uint8_t* index) {
  const uint8_t taps[4] = {top[0], top[1], bottom[0], bottom[1]};
  uint8_t i = 0;
  for (uint8_t t = 1; t < 4; ++t) i = taps[t] > taps[i] ? t : i;
  *best = taps[i];
  if (index != nullptr) *index = i;
}

// 16 bytes of v's 16-bit lanes (each below 256) in order, in the low half.
__m128i PackWords(__m256i v) {
  return _mm256_castsi256_si128(_mm256_permute4x64_epi64(_mm256_packus_epi16(v, v), 0x08));
}

// An output row of a 2x2 pool of stride 2, 16 windows at a time: each input row's even
// and odd bytes taken apart as 16-bit lanes and compared in window order. A vector
// reads the 32 input bytes of its 16 windows, all inside the row; the last windows go
// one by one.
void PoolRow2x2(const uint8_t* top, const uint8_t* bottom, int out_w, uint8_t* y, uint8_t* argmax) {
  const __m256i low_bytes = _mm256_set1_epi16(0x00ff);
  int ox = 0;
  for (; ox + 16 <= out_w; ox += 16) {
    const __m256i rows[2] = {_mm256_loadu_si256(reinterpret_cast<const __m256i*>(top + 2 * ox)),
                             _mm256_loadu_si256(reinterpret_cast<const __m256i*>(bottom + 2 * ox))};
    __m256i best = _mm256_and_si256(rows[0], low_bytes), index = _mm256_setzero_si256();
    for (int t = 1; t < 4; ++t) {
      const __m256i row = rows[t / 2];
      const __m256i tap = t % 2 == 0 ? _mm256_and_si256(row, low_bytes) : _mm256_srli_epi16(row, 8);
      const __m256i larger = _mm256_cmpgt_epi16(tap, best);
      best = _mm256_max_epi16(best, tap);
      index = _mm256_blendv_epi8(index, _mm256_set1_epi16(static_cast<int16_t>(t)), larger);
    }
    _mm_storeu_si128(reinterpret_cast<__m128i*>(y + ox), PackWords(best));
    if (argmax != nullptr) _mm_storeu_si128(reinterpret_cast<__m128i*>(argmax + ox), PackWords(index));
  }
  for (; ox < out_w; ++ox) {
    PoolWindow(top + 2 * ox, bottom + 2 * ox, y + ox, argmax == nullptr ? nullptr : argmax + ox);
  }
}

}  // namespace

// 2x2 windows of stride 2 by PoolRow2x2; other pools: the loops.
void MaxPoolForwardAvx2(const Stage& s, const uint8_t* x, uint8_t* y, uint8_t* argmax) {
  if (s.kernel != 2 || s.stride != 2) return MaxPoolForwardLoops(s, x, y, argmax);
  for (int c = 0; c < s.out_c; ++c) {
    for (int oy = 0; oy < s.out_h; ++oy) {
      const uint8_t* top = x + (int64_t{c} * s.in_h + 2 * oy) * s.in_w;
      const int64_t o = (int64_t{c} * s.out_h + oy) * s.out_w;
      PoolRow2x2(top, top + s.in_w, s.out_w, y + o, argmax == nullptr ? nullptr : argmax + o);
    }
  }
}

namespace {

// 4 bytes of y widened to int64 lanes.
__m256i Bytes4(const uint8_t* y) {
  int32_t word;
  std::memcpy(&word, y, 4);
  return _mm256_cvtepu8_epi64(_mm_cvtsi32_si128(word));
}

// The lanes whose y byte is nonzero (all ones), or every lane without y.
__m256i Passes4(const uint8_t* y) {
  if (y == nullptr) return _mm256_set1_epi64x(-1);
  return _mm256_xor_si256(_mm256_cmpeq_epi64(Bytes4(y), _mm256_setzero_si256()), _mm256_set1_epi64x(-1));
}

// RoundToInt16Loop on 4 int64: the rounding shift (LoopShift's half and right only, as
// the loops use), then the clamp to [-32767, 32767] in int64.
__m256i RoundToInt16x4(__m256i v, const Shift4& rounding) {
  const __m256i r = ApplyShift4(v, rounding);
  const __m256i top = _mm256_set1_epi64x(32767), bottom = _mm256_set1_epi64x(-32767);
  const __m256i upper = _mm256_blendv_epi8(r, top, _mm256_cmpgt_epi64(r, top));
  return _mm256_blendv_epi8(upper, bottom, _mm256_cmpgt_epi64(bottom, upper));
}

// 4 int64 lanes within int16 to 4 int16 at out.
void StoreInt16x4(int16_t* out, __m256i v) {
  const __m128i words = LowWords(v);
  _mm_storel_epi64(reinterpret_cast<__m128i*>(out), _mm_packs_epi32(words, words));
}

// The rounding of RoundToInt16Loop for `shift`: no left shift, whatever its sign.
Shift4 RoundingShift4(int shift) { return MakeShift4(shift > 0 ? shift : 0); }

}  // namespace

// 4 values at a time: |e| as uint64 (x ^ sign - sign, 2^63 for INT64_MIN), compared
// unsigned through the sign bit flipped (AVX2 has no unsigned 64-bit compare).
uint64_t MaskedMaxAbsAvx2(const int64_t* error, const uint8_t* y, int64_t length) {
  const __m256i flip = _mm256_set1_epi64x(INT64_MIN);
  __m256i best = _mm256_setzero_si256();
  int64_t i = 0;
  for (; i + 4 <= length; i += 4) {
    const __m256i x = _mm256_loadu_si256(reinterpret_cast<const __m256i*>(error + i));
    const __m256i sign = _mm256_cmpgt_epi64(_mm256_setzero_si256(), x);
    const __m256i a = _mm256_and_si256(_mm256_sub_epi64(_mm256_xor_si256(x, sign), sign),
                                       Passes4(y == nullptr ? nullptr : y + i));
    const __m256i larger = _mm256_cmpgt_epi64(_mm256_xor_si256(a, flip), _mm256_xor_si256(best, flip));
    best = _mm256_blendv_epi8(best, a, larger);
  }
  alignas(32) uint64_t lanes[4];
  _mm256_store_si256(reinterpret_cast<__m256i*>(lanes), best);
  uint64_t result = MaskedMaxAbsLoops(error + i, y == nullptr ? nullptr : y + i, length - i);
  for (uint64_t lane : lanes) result = lane > result ? lane : result;
  return result;
}

// 4 values at a time: E rounded and clamped in int64, masked by y, stored as int16;
// sum E and sum E y in int64 lanes (E y by vpmuldq: both fit int32), max |E| in the
// low int32 of each lane (|E| <= 32767). The tail: the loops, their sums added.
ErrorRowSums RoundErrorRowAvx2(const int64_t* error, const uint8_t* y, int64_t length, int shift, int16_t* e16) {
  const Shift4 rounding = RoundingShift4(shift);
  __m256i sum_e = _mm256_setzero_si256(), sum_ey = _mm256_setzero_si256(), largest = _mm256_setzero_si256();
  int64_t i = 0;
  for (; i + 4 <= length; i += 4) {
    __m256i e = RoundToInt16x4(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(error + i)), rounding);
    if (y != nullptr) {
      const __m256i yv = Bytes4(y + i);
      e = _mm256_andnot_si256(_mm256_cmpeq_epi64(yv, _mm256_setzero_si256()), e);
      sum_ey = _mm256_add_epi64(sum_ey, _mm256_mul_epi32(e, yv));
    }
    StoreInt16x4(e16 + i, e);
    sum_e = _mm256_add_epi64(sum_e, e);
    largest = _mm256_max_epi32(largest, _mm256_abs_epi32(e));  // odd int32: 0 or 1, below any even one that counts
  }
  ErrorRowSums sums = RoundErrorRowLoops(error + i, y == nullptr ? nullptr : y + i, length - i, shift, e16 + i);
  alignas(32) int64_t e_lanes[4], ey_lanes[4];
  alignas(32) int32_t abs_lanes[8];
  _mm256_store_si256(reinterpret_cast<__m256i*>(e_lanes), sum_e);
  _mm256_store_si256(reinterpret_cast<__m256i*>(ey_lanes), sum_ey);
  _mm256_store_si256(reinterpret_cast<__m256i*>(abs_lanes), largest);
  for (int k = 0; k < 4; ++k) {
    sums.e += e_lanes[k];
    sums.ey += ey_lanes[k];
    const uint64_t a = static_cast<uint64_t>(abs_lanes[2 * k]);
    sums.max_abs = a > sums.max_abs ? a : sums.max_abs;
  }
  return sums;
}

// 4 values at a time: E m by vpmuldq (E int16, m an int32 multiplier: the trainer
// passes Stage::multiplier), then RoundToInt16x4.
void ScaleErrorRowAvx2(const int16_t* e16, int64_t m, int shift, int64_t length, int16_t* d16) {
  if (m < INT32_MIN || m > INT32_MAX) return ScaleErrorRowLoops(e16, m, shift, length, d16);
  const Shift4 rounding = RoundingShift4(shift);
  const __m256i mv = _mm256_set1_epi64x(m);
  int64_t i = 0;
  for (; i + 4 <= length; i += 4) {
    const __m256i e = _mm256_cvtepi16_epi64(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(e16 + i)));
    StoreInt16x4(d16 + i, RoundToInt16x4(_mm256_mul_epi32(e, mv), rounding));
  }
  ScaleErrorRowLoops(e16 + i, m, shift, length - i, d16 + i);
}

namespace {

// UnpoolRow2x2Loops 8 windows at a time: each window's value goes to one of the 4
// halves of its two 32-bit words (top row, bottom row) by its argmax; the last
// windows: the loops.
void UnpoolRow2x2(const int16_t* d, const uint8_t* a, int16_t* top, int16_t* bottom, int n) {
  int ox = 0;
  for (; ox + 8 <= n; ox += 8) {
    const __m256i v = _mm256_cvtepu16_epi32(_mm_loadu_si128(reinterpret_cast<const __m128i*>(d + ox)));
    const __m256i where = _mm256_cvtepu8_epi32(_mm_loadl_epi64(reinterpret_cast<const __m128i*>(a + ox)));
    auto at = [&](int tap) { return _mm256_cmpeq_epi32(where, _mm256_set1_epi32(tap)); };
    const __m256i high = _mm256_slli_epi32(v, 16);
    const __m256i up = _mm256_or_si256(_mm256_and_si256(at(0), v), _mm256_and_si256(at(1), high));
    const __m256i down = _mm256_or_si256(_mm256_and_si256(at(2), v), _mm256_and_si256(at(3), high));
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(top + 2 * ox), up);
    _mm256_storeu_si256(reinterpret_cast<__m256i*>(bottom + 2 * ox), down);
  }
  UnpoolRow2x2Loops(d + ox, a + ox, top + 2 * ox, bottom + 2 * ox, n - ox);
}

}  // namespace

void MaxPoolUnpoolAvx2(const Stage& s, const int16_t* dy, const uint8_t* argmax, int16_t* dx) {
  MaxPoolUnpoolRows(s, dy, argmax, dx, UnpoolRow2x2);
}

// SquareRootBits for 16 values at a time, four vectors interleaved so that the
// multiply-compare-select chain of one hides behind the others. t < 2^32, so the
// square is vpmuludq's 32 x 32 -> 64-bit product, compared unsigned through the sign
// bit flipped. The last values: the loops.
void SquareRootsAvx2(const uint64_t* v, int64_t n, uint64_t* root) {
  constexpr int kVectors = 4;
  const __m256i flip = _mm256_set1_epi64x(INT64_MIN);
  int64_t i = 0;
  for (; i + 4 * kVectors <= n; i += 4 * kVectors) {
    __m256i x[kVectors], r[kVectors];
    for (int k = 0; k < kVectors; ++k) {
      x[k] = _mm256_xor_si256(_mm256_loadu_si256(reinterpret_cast<const __m256i*>(v + i + 4 * k)), flip);
      r[k] = _mm256_setzero_si256();
    }
    for (int b = 31; b >= 0; --b) {
      const __m256i bit = _mm256_set1_epi64x(int64_t{1} << b);
      for (int k = 0; k < kVectors; ++k) {
        const __m256i t = _mm256_or_si256(r[k], bit);
        const __m256i above = _mm256_cmpgt_epi64(_mm256_xor_si256(_mm256_mul_epu32(t, t), flip), x[k]);
        r[k] = _mm256_blendv_epi8(t, r[k], above);  // t * t <= x: keep the bit
      }
    }
    for (int k = 0; k < kVectors; ++k) _mm256_storeu_si256(reinterpret_cast<__m256i*>(root + i + 4 * k), r[k]);
  }
  SquareRootsLoops(v + i, n - i, root + i);
}

void AdamMomentsAvx2(const int64_t* g, int64_t n, int g_shift, int64_t c1, int64_t c2, int root_shift, int64_t* m,
                     int64_t* v, uint64_t* root_input) {
  AdamMomentsLoops(g, n, g_shift, c1, c2, root_shift, m, v, root_input);  // the compiler's vectors
}

}  // namespace nanotune::quant
