#include "core/nn/internal/simple_layers.h"

#if defined(__AVX512F__) && defined(__BMI2__)
#include <immintrin.h>
#endif

#include <algorithm>
#include <cassert>
#include <limits>

#include "core/nn/internal/mask_kernels.h"
#include "core/nn/internal/parallel.h"
#include "core/util/mix64.h"

namespace nanotune::nn {

void ReLU::Forward(const BatchActivation& x, BatchActivation* y, const LayerContext& ctx) {
  const int64_t m = x.per_channel();
  y->Resize(x.batch(), x.shape());
  const bool keep = ctx.training && needs_.input_grad;
  if (keep) {
    mask_.Resize(x.shape().c, m, 1);
  } else {
    mask_.Clear();
  }
  ParallelFor(x.shape().c, ctx.threads, [&](int64_t c) {
    const float* in = x.channel(c);
    float* out = y->channel(c);
    // NaN stays NaN, as ONNX and PyTorch define Relu (std::max(0.0f, NaN) would be 0).
    for (int64_t i = 0; i < m; ++i) out[i] = in[i] < 0.0f ? 0.0f : in[i];
    if (keep) PackPositive(out, m, mask_.row(c));
  });
}

void ReLU::Backward(const BatchActivation&, const BatchActivation& dy, BatchActivation* dx,
                    const LayerContext& ctx) {
  if (dx == nullptr) return;
  const int64_t m = dy.per_channel();
  dx->Resize(dy.batch(), dy.shape());
  ParallelFor(dy.shape().c, ctx.threads, [&](int64_t c) {
    ApplyMask(mask_.row(c), dy.channel(c), 1.0f, m, dx->channel(c));
  });
}

namespace {
constexpr int kMaxRow = 512;  // output row width of the 2x2 fast path's index buffer

#if defined(__AVX512F__) && defined(__BMI2__)
// 16 outputs of a 2x2 / stride-2 max-pool from rows r0 and r1 (32 values each);
// returns their argmax codes, 2 bits each (kh * 2 + kw), output k at bits 2k.
inline uint32_t MaxPool2x2x16(const float* r0, const float* r1, float* out) {
  const __m512i even = _mm512_set_epi32(30, 28, 26, 24, 22, 20, 18, 16, 14, 12, 10, 8, 6, 4, 2, 0);
  const __m512i odd = _mm512_set_epi32(31, 29, 27, 25, 23, 21, 19, 17, 15, 13, 11, 9, 7, 5, 3, 1);
  const __m512 r0_lo = _mm512_loadu_ps(r0), r0_hi = _mm512_loadu_ps(r0 + 16);
  const __m512 r1_lo = _mm512_loadu_ps(r1), r1_hi = _mm512_loadu_ps(r1 + 16);
  const __m512 a = _mm512_permutex2var_ps(r0_lo, even, r0_hi), b = _mm512_permutex2var_ps(r0_lo, odd, r0_hi);
  const __m512 c = _mm512_permutex2var_ps(r1_lo, even, r1_hi), d = _mm512_permutex2var_ps(r1_lo, odd, r1_hi);
  // First maximum wins (PyTorch): a later value is taken only when strictly greater.
  const __mmask16 take_b = _mm512_cmp_ps_mask(b, a, _CMP_GT_OQ);
  const __mmask16 take_d = _mm512_cmp_ps_mask(d, c, _CMP_GT_OQ);
  const __m512 top = _mm512_mask_mov_ps(a, take_b, b), bottom = _mm512_mask_mov_ps(c, take_d, d);
  const __mmask16 take_bottom = _mm512_cmp_ps_mask(bottom, top, _CMP_GT_OQ);
  _mm512_storeu_ps(out, _mm512_mask_mov_ps(top, take_bottom, bottom));
  const uint32_t kw = (take_bottom & take_d) | (~take_bottom & take_b & 0xFFFF);
  return _pdep_u32(kw, 0x55555555u) | _pdep_u32(take_bottom, 0xAAAAAAAAu);
}

// The backward of MaxPool2x2x16: routes 16 gradients to their argmax positions in
// rows r0 and r1 (32 values each), zero elsewhere.
inline void MaxPool2x2x16Backward(uint32_t codes, const float* g, float* r0, float* r1) {
  const __m512i lo = _mm512_set_epi32(23, 7, 22, 6, 21, 5, 20, 4, 19, 3, 18, 2, 17, 1, 16, 0);
  const __m512i hi = _mm512_set_epi32(31, 15, 30, 14, 29, 13, 28, 12, 27, 11, 26, 10, 25, 9, 24, 8);
  const __mmask16 kw = static_cast<__mmask16>(_pext_u32(codes, 0x55555555u));
  const __mmask16 kh = static_cast<__mmask16>(_pext_u32(codes, 0xAAAAAAAAu));
  const __m512 value = _mm512_loadu_ps(g);
  const __m512 a = _mm512_maskz_mov_ps(~kh & ~kw, value), b = _mm512_maskz_mov_ps(~kh & kw, value);
  const __m512 c = _mm512_maskz_mov_ps(kh & ~kw, value), d = _mm512_maskz_mov_ps(kh & kw, value);
  _mm512_storeu_ps(r0, _mm512_permutex2var_ps(a, lo, b));
  _mm512_storeu_ps(r0 + 16, _mm512_permutex2var_ps(a, hi, b));
  _mm512_storeu_ps(r1, _mm512_permutex2var_ps(c, lo, d));
  _mm512_storeu_ps(r1 + 16, _mm512_permutex2var_ps(c, hi, d));
}
constexpr int kPoolVector = 16;
#else
constexpr int kPoolVector = 0;  // no vector path
#endif
}  // namespace

void MaxPool2d::Forward(const BatchActivation& x, BatchActivation* y, const LayerContext& ctx) {
  const int k = spec_.kernel, s = spec_.stride;
  const FeatureShape in = spec_.input, out = spec_.output;
  const int batch = x.batch();
  y->Resize(batch, out);
  const bool keep = ctx.training && needs_.input_grad;
  const int bits = PackedBits::BitsFor(k * k - 1);
  if (keep) {
    argmax_.Resize(in.c, y->per_channel(), bits);
  } else {
    argmax_.Clear();
  }
  const bool window2 = k == 2 && s == 2;
  ParallelFor(in.c, ctx.threads, [&](int64_t c) {
    PackedBits::Writer indices(keep ? argmax_.row(c) : nullptr, bits);
    uint8_t row_indices[kMaxRow];
    for (int n = 0; n < batch; ++n) {
      const float* src = x.channel(c) + n * x.pixels();
      float* dst = y->channel(c) + n * y->pixels();
      if (window2 && out.w <= kMaxRow) {
        // The common 2x2 / stride 2 window, branch-free so the compiler vectorises it.
        for (int oh = 0; oh < out.h; ++oh) {
          const float* r0 = src + int64_t{2 * oh} * in.w;
          const float* r1 = r0 + in.w;
          float* o = dst + int64_t{oh} * out.w;
          int ow = 0;
#if defined(__AVX512F__) && defined(__BMI2__)
          for (; ow + kPoolVector <= out.w; ow += kPoolVector) {
            const uint32_t codes = MaxPool2x2x16(r0 + 2 * ow, r1 + 2 * ow, o + ow);
            if (keep) indices.PutMany(codes, kPoolVector);
          }
#endif
          const int vector_end = ow;
          for (; ow < out.w; ++ow) {
            const float a = r0[2 * ow], b = r0[2 * ow + 1], cc = r1[2 * ow], d = r1[2 * ow + 1];
            const float top = b > a ? b : a, bottom = d > cc ? d : cc;
            const uint8_t top_index = b > a ? 1 : 0, bottom_index = d > cc ? 3 : 2;
            o[ow] = bottom > top ? bottom : top;  // first maximum wins, as in PyTorch
            row_indices[ow] = bottom > top ? bottom_index : top_index;
          }
          if (keep) {
            for (int k = vector_end; k < out.w; ++k) indices.Put(row_indices[k]);
          }
        }
        continue;
      }
      for (int oh = 0; oh < out.h; ++oh) {
        for (int ow = 0; ow < out.w; ++ow) {
          float best = -std::numeric_limits<float>::infinity();
          int best_index = 0;
          for (int kh = 0; kh < k; ++kh) {
            const float* row = src + int64_t{oh * s + kh} * in.w + ow * s;
            for (int kw = 0; kw < k; ++kw) {
              if (row[kw] > best) {  // first maximum wins, as in PyTorch
                best = row[kw];
                best_index = kh * k + kw;
              }
            }
          }
          dst[int64_t{oh} * out.w + ow] = best;
          if (keep) indices.Put(best_index);
        }
      }
    }
    if (keep) indices.Flush();
  });
}

void MaxPool2d::Backward(const BatchActivation&, const BatchActivation& dy, BatchActivation* dx,
                         const LayerContext& ctx) {
  if (dx == nullptr) return;
  const int k = spec_.kernel, s = spec_.stride;
  const FeatureShape in = spec_.input, out = spec_.output;
  const int batch = dy.batch();
  dx->Resize(batch, in);
  // Windows that tile the input exactly write every input value below; otherwise
  // (overlap or uncovered borders) start from zero and accumulate.
  const bool tiles = k == s && in.h == out.h * s && in.w == out.w * s;
  if (!tiles) dx->SetZero();
  const int bits = argmax_.bits();
  const bool window2 = tiles && k == 2 && out.w <= kMaxRow;
  ParallelFor(in.c, ctx.threads, [&](int64_t c) {
    PackedBits::Reader indices(argmax_.row(c), bits);
    uint8_t row_indices[kMaxRow];
    for (int n = 0; n < batch; ++n) {
      const float* g = dy.channel(c) + n * dy.pixels();
      float* dst = dx->channel(c) + n * dx->pixels();
      if (window2) {
        for (int oh = 0; oh < out.h; ++oh) {
          const float* go = g + int64_t{oh} * out.w;
          float* r0 = dst + int64_t{2 * oh} * in.w;
          float* r1 = r0 + in.w;
          int ow = 0;
#if defined(__AVX512F__) && defined(__BMI2__)
          for (; ow + kPoolVector <= out.w; ow += kPoolVector) {
            MaxPool2x2x16Backward(static_cast<uint32_t>(indices.NextMany(kPoolVector)), go + ow, r0 + 2 * ow,
                                  r1 + 2 * ow);
          }
#endif
          for (int k = ow; k < out.w; ++k) row_indices[k] = static_cast<uint8_t>(indices.Next());
          for (; ow < out.w; ++ow) {
            const int index = row_indices[ow];
            const float value = go[ow];
            r0[2 * ow] = index == 0 ? value : 0.0f;
            r0[2 * ow + 1] = index == 1 ? value : 0.0f;
            r1[2 * ow] = index == 2 ? value : 0.0f;
            r1[2 * ow + 1] = index == 3 ? value : 0.0f;
          }
        }
        continue;
      }
      for (int oh = 0; oh < out.h; ++oh) {
        for (int ow = 0; ow < out.w; ++ow) {
          const int index = static_cast<int>(indices.Next());
          const float value = g[int64_t{oh} * out.w + ow];
          float* window = dst + int64_t{oh * s} * in.w + ow * s;
          if (tiles) {
            for (int kh = 0; kh < k; ++kh) {
              for (int kw = 0; kw < k; ++kw) window[int64_t{kh} * in.w + kw] = kh * k + kw == index ? value : 0.0f;
            }
          } else {
            window[int64_t{index / k} * in.w + index % k] += value;
          }
        }
      }
    }
  });
}

void Dropout::Forward(const BatchActivation& x, BatchActivation* y, const LayerContext& ctx) {
  y->Resize(x.batch(), x.shape());
  active_ = ctx.training && ctx.dropout && spec_.dropout_p > 0.0f;
  if (!active_) {
    std::copy(x.data(), x.data() + x.size(), y->data());
    mask_.Clear();
    return;
  }
  const float p = spec_.dropout_p;
  const float scale = 1.0f / (1.0f - p);
  // Keep when the top 24 bits of the hash, as a fraction, are >= p.
  const uint64_t threshold = static_cast<uint64_t>(static_cast<double>(p) * (1u << 24));
  const int64_t features = x.shape().count();
  const int batch = x.batch();
  mask_.Resize(1, features * batch, 1);
  uint64_t* mask = mask_.row(0);
  const uint64_t base = Mix64(ctx.dropout_seed ^ Mix64(ctx.step));
  for (int64_t f = 0; f < features; ++f) {
    // Feature-major layout (F, N): element (f, n) at f * batch + n.
    for (int n = 0; n < batch; ++n) {
      const int64_t i = f * batch + n;
      const uint64_t h = Mix64(base ^ Mix64((uint64_t(n) << 32) | uint64_t(f)));
      const bool kept = (h >> 40) >= threshold;
      if (kept) PackedBits::Set(mask, i, 1, 1);
      y->data()[i] = kept ? x.data()[i] * scale : 0.0f;
    }
  }
}

void Dropout::Backward(const BatchActivation&, const BatchActivation& dy, BatchActivation* dx,
                       const LayerContext&) {
  if (dx == nullptr) return;
  dx->Resize(dy.batch(), dy.shape());
  if (!active_) {
    std::copy(dy.data(), dy.data() + dy.size(), dx->data());
    return;
  }
  const float scale = 1.0f / (1.0f - spec_.dropout_p);
  const uint64_t* mask = mask_.row(0);
  for (int64_t i = 0; i < dy.size(); ++i) {
    dx->data()[i] = PackedBits::Get(mask, i, 1) ? dy.data()[i] * scale : 0.0f;
  }
}

void Flatten::Forward(const BatchActivation& x, BatchActivation* y, const LayerContext&) {
  const int batch = x.batch();
  const int64_t pixels = x.pixels();
  y->Resize(batch, spec_.output);
  // (C, N, HW) -> (C*HW, N)
  for (int c = 0; c < x.shape().c; ++c) {
    for (int n = 0; n < batch; ++n) {
      const float* src = x.channel(c) + n * pixels;
      for (int64_t p = 0; p < pixels; ++p) y->data()[(c * pixels + p) * batch + n] = src[p];
    }
  }
}

void Flatten::Backward(const BatchActivation&, const BatchActivation& dy, BatchActivation* dx,
                       const LayerContext&) {
  if (dx == nullptr) return;
  const int batch = dy.batch();
  dx->Resize(batch, spec_.input);
  const int64_t pixels = dx->pixels();
  for (int c = 0; c < spec_.input.c; ++c) {
    for (int n = 0; n < batch; ++n) {
      float* dst = dx->channel(c) + n * pixels;
      for (int64_t p = 0; p < pixels; ++p) dst[p] = dy.data()[(c * pixels + p) * batch + n];
    }
  }
}

}  // namespace nanotune::nn
