#pragma once
// Bit masks over float rows (one bit per value, bit i of word i / 64), the layout
// of a 1-bit PackedBits row. AVX-512 turns 16 comparisons into one mask register;
// the scalar loops are the reference and the fallback.

#include <cstdint>

#if defined(__AVX512F__)
#include <immintrin.h>
#endif

namespace nanotune::nn {

// mask bit i = (values[i] > 0), for i < count. Words must be zeroed past the data.
inline void PackPositive(const float* values, int64_t count, uint64_t* mask) {
  int64_t i = 0;
#if defined(__AVX512F__)
  const __m512 zero = _mm512_setzero_ps();
  for (; i + 64 <= count; i += 64) {
    uint64_t word = 0;
    for (int q = 0; q < 4; ++q) {
      const __mmask16 bits = _mm512_cmp_ps_mask(_mm512_loadu_ps(values + i + 16 * q), zero, _CMP_GT_OQ);
      word |= static_cast<uint64_t>(bits) << (16 * q);
    }
    mask[i >> 6] = word;
  }
#endif
  for (; i < count; i += 64) {
    uint64_t word = 0;
    const int64_t len = count - i < 64 ? count - i : 64;
    for (int64_t b = 0; b < len; ++b) word |= static_cast<uint64_t>(values[i + b] > 0.0f) << b;
    mask[i >> 6] = word;
  }
}

// out[i] = mask bit i ? in[i] * scale : 0, for i < count (out may alias in).
inline void ApplyMask(const uint64_t* mask, const float* in, float scale, int64_t count, float* out) {
  int64_t i = 0;
#if defined(__AVX512F__)
  const __m512 s = _mm512_set1_ps(scale);
  for (; i + 64 <= count; i += 64) {
    const uint64_t word = mask[i >> 6];
    for (int q = 0; q < 4; ++q) {
      const __mmask16 bits = static_cast<__mmask16>(word >> (16 * q));
      _mm512_storeu_ps(out + i + 16 * q, _mm512_maskz_mul_ps(bits, _mm512_loadu_ps(in + i + 16 * q), s));
    }
  }
#endif
  for (; i < count; ++i) out[i] = ((mask[i >> 6] >> (i & 63)) & 1) ? in[i] * scale : 0.0f;
}

}  // namespace nanotune::nn
