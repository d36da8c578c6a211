// kernels_loops.h compiled for AVX-512, and the VNNI conv forward (quant/CMakeLists.txt
// sets the flags).
#include <immintrin.h>

#include "quant/int/kernels_isa.h"
#include "quant/int/kernels_loops.h"

namespace nanotune::quant {
namespace {

int64_t Groups(const Stage& s) { return (s.taps() + 3) / 4; }
int64_t PaddedPixels(const Stage& s) { return (int64_t{s.out_pixels()} + 15) / 16 * 16; }

}  // namespace

void Im2ColAvx512(const Stage& s, const uint8_t* x, uint8_t* col) { Im2ColLoops(s, x, col); }

void ForwardAccumulateAvx512(const Stage& s, const uint8_t* x, uint8_t* col, int32_t* acc) {
  ForwardAccumulateLoops(s, x, col, acc);
}

void InputGradientGroupAvx512(const Stage& s, const int16_t* d, int count, int32_t* dcol, int64_t* dx) {
  InputGradientGroupLoops(s, d, count, dcol, dx);
}

void WeightGradientRowsAvx512(const int16_t* d, const uint8_t* col, int out_c, int taps, int64_t length, int64_t* g) {
  WeightGradientRowsLoops(d, col, out_c, taps, length, g);
}

void ForwardAccumulateVnni(const Stage& s, const uint8_t* x, uint8_t* scratch, int32_t* acc) {
  const int taps = s.taps(), pixels = s.out_pixels();
  const int64_t groups = Groups(s), padded = PaddedPixels(s);
  uint8_t* col = scratch;
  uint8_t* packed = scratch + int64_t{taps} * pixels;  // [group][pixel][4 taps], zero padded
  Im2ColLoops(s, x, col);
  for (int64_t b = 0; b < groups * padded * 4; ++b) packed[b] = 0;
  for (int t = 0; t < taps; ++t) {
    const uint8_t* row = col + int64_t{t} * pixels;
    uint8_t* dst = packed + (t / 4) * padded * 4 + (t % 4);
    for (int p = 0; p < pixels; ++p) dst[p * 4] = row[p];
  }
  for (int oc = 0; oc < s.out_c; ++oc) {
    const int8_t* w = s.weight.data() + int64_t{oc} * taps;
    int32_t* out = acc + int64_t{oc} * pixels;
    for (int64_t p0 = 0; p0 < padded; p0 += 16) {
      __m512i sum = _mm512_setzero_si512();
      for (int64_t g = 0; g < groups; ++g) {
        int32_t w4 = 0;  // four int8 weights of taps 4g..4g+3 (0 beyond the last tap)
        for (int j = 0; j < 4 && 4 * g + j < taps; ++j) {
          w4 |= static_cast<int32_t>(static_cast<uint8_t>(w[4 * g + j])) << (8 * j);
        }
        const __m512i a = _mm512_loadu_si512(packed + (g * padded + p0) * 4);
        sum = _mm512_dpbusd_epi32(sum, a, _mm512_set1_epi32(w4));
      }
      const int64_t remaining = pixels - p0 < 16 ? pixels - p0 : 16;
      const __mmask16 mask = static_cast<__mmask16>((1u << remaining) - 1);
      _mm512_mask_storeu_epi32(out + p0, mask, sum);
    }
  }
}

}  // namespace nanotune::quant
