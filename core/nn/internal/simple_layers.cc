#include "core/nn/internal/simple_layers.h"

#include <algorithm>
#include <cassert>
#include <limits>

#include "core/nn/internal/kernel_table.h"
#include "core/nn/internal/mask_kernels.h"
#include "core/nn/internal/parallel.h"
#include "core/nn/internal/pool_rows.h"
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
  const bool window2 = k == 2 && s == 2 && out.w <= kMaxPoolRow;
  const KernelTable& kernels = Kernels();
  ParallelFor(in.c, ctx.threads, [&](int64_t c) {
    PackedBits::Writer indices(keep ? argmax_.row(c) : nullptr, bits);
    for (int n = 0; n < batch; ++n) {
      const float* src = x.channel(c) + n * x.pixels();
      float* dst = y->channel(c) + n * y->pixels();
      if (window2) {
        for (int oh = 0; oh < out.h; ++oh) {
          const float* r0 = src + int64_t{2 * oh} * in.w;
          MaxPool2x2Row(kernels, r0, r0 + in.w, out.w, dst + int64_t{oh} * out.w, keep ? &indices : nullptr);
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
  const bool window2 = tiles && k == 2 && out.w <= kMaxPoolRow;
  const KernelTable& kernels = Kernels();
  ParallelFor(in.c, ctx.threads, [&](int64_t c) {
    PackedBits::Reader indices(argmax_.row(c), bits);
    for (int n = 0; n < batch; ++n) {
      const float* g = dy.channel(c) + n * dy.pixels();
      float* dst = dx->channel(c) + n * dx->pixels();
      if (window2) {
        for (int oh = 0; oh < out.h; ++oh) {
          float* r0 = dst + int64_t{2 * oh} * in.w;
          MaxPool2x2RowBackward(kernels, &indices, g + int64_t{oh} * out.w, out.w, r0, r0 + in.w);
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
  const int64_t count = features * batch;
  mask_.Resize(1, count, 1);
  uint64_t* const mask = mask_.row(0);
  const float* const in = x.data();
  float* const out = y->data();
  const uint64_t base = Mix64(ctx.dropout_seed ^ Mix64(ctx.step));
  // Each element's hash is its own, so the mask is built a word at a time, in parallel.
  const int64_t words = (count + 63) / 64;
  constexpr int64_t kWordsPerTask = 16;
  ParallelFor((words + kWordsPerTask - 1) / kWordsPerTask, ctx.threads, [&](int64_t task) {
    const int64_t word_end = std::min(words, (task + 1) * kWordsPerTask);
    for (int64_t w = task * kWordsPerTask; w < word_end; ++w) {
      uint64_t word = 0;
      const int64_t end = std::min(count, (w + 1) * 64);
      // Feature-major layout (F, N): element (f, n) at f * batch + n. (Stepped, not
      // divided per element: a 64-bit division cost more than the two hashes.)
      uint64_t f = static_cast<uint64_t>(w * 64 / batch), n = static_cast<uint64_t>(w * 64 % batch);
      for (int64_t i = w * 64; i < end; ++i) {
        const uint64_t h = Mix64(base ^ Mix64((n << 32) | f));
        const bool kept = (h >> 40) >= threshold;
        word |= uint64_t{kept} << (i - w * 64);
        out[i] = kept ? in[i] * scale : 0.0f;
        if (++n == static_cast<uint64_t>(batch)) {
          n = 0;
          ++f;
        }
      }
      mask[w] = word;
    }
  });
}

void Dropout::Backward(const BatchActivation&, const BatchActivation& dy, BatchActivation* dx,
                       const LayerContext&) {
  if (dx == nullptr) return;
  dx->Resize(dy.batch(), dy.shape());
  if (!active_) {
    std::copy(dy.data(), dy.data() + dy.size(), dx->data());
    return;
  }
  ApplyMask(mask_.row(0), dy.data(), 1.0f / (1.0f - spec_.dropout_p), dy.size(), dx->data());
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
