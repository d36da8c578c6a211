#include "core/nn/internal/simple_layers.h"

#include <algorithm>
#include <cassert>
#include <limits>

#include "core/nn/internal/kernel_table.h"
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
  const KernelTable& kernels = Kernels();
  // Outputs per row the level's vector kernel takes (a multiple of 16), the rest scalar.
  const int vector_outputs = kernels.pool_vector > 0 ? out.w / kernels.pool_vector * kernels.pool_vector : 0;
  ParallelFor(in.c, ctx.threads, [&](int64_t c) {
    PackedBits::Writer indices(keep ? argmax_.row(c) : nullptr, bits);
    uint8_t row_indices[kMaxRow];
    uint32_t codes[kMaxRow / 16];
    for (int n = 0; n < batch; ++n) {
      const float* src = x.channel(c) + n * x.pixels();
      float* dst = y->channel(c) + n * y->pixels();
      if (window2 && out.w <= kMaxRow) {
        // The common 2x2 / stride 2 window, branch-free so the compiler vectorises it.
        for (int oh = 0; oh < out.h; ++oh) {
          const float* r0 = src + int64_t{2 * oh} * in.w;
          const float* r1 = r0 + in.w;
          float* o = dst + int64_t{oh} * out.w;
          int ow = vector_outputs;
          if (vector_outputs > 0) {
            kernels.max_pool_2x2(r0, r1, vector_outputs, o, codes);
            if (keep) {
              for (int q = 0; q < vector_outputs / 16; ++q) indices.PutMany(codes[q], 16);
            }
          }
          const int vector_end = ow;
          const int tail = out.w - vector_end;
          if (tail > 0 && kernels.pool_vector == 16) {
            // The row's last outputs through the vector kernel too, on 16-output rows
            // padded with -inf (which never wins): the same values and codes, without
            // the scalar loop and its one-at-a-time index writes.
            constexpr float kLowest = -std::numeric_limits<float>::infinity();
            alignas(64) float t0[32], t1[32], t_out[16];
            std::fill(std::copy(r0 + 2 * vector_end, r0 + 2 * out.w, t0), t0 + 32, kLowest);
            std::fill(std::copy(r1 + 2 * vector_end, r1 + 2 * out.w, t1), t1 + 32, kLowest);
            uint32_t tail_codes;
            kernels.max_pool_2x2(t0, t1, 16, t_out, &tail_codes);
            std::copy(t_out, t_out + tail, o + vector_end);
            if (keep) indices.PutMany(tail_codes & ((uint64_t{1} << (2 * tail)) - 1), tail);
            continue;
          }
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
  const KernelTable& kernels = Kernels();
  const int vector_outputs = kernels.pool_vector > 0 ? out.w / kernels.pool_vector * kernels.pool_vector : 0;
  ParallelFor(in.c, ctx.threads, [&](int64_t c) {
    PackedBits::Reader indices(argmax_.row(c), bits);
    uint8_t row_indices[kMaxRow];
    uint32_t codes[kMaxRow / 16];
    for (int n = 0; n < batch; ++n) {
      const float* g = dy.channel(c) + n * dy.pixels();
      float* dst = dx->channel(c) + n * dx->pixels();
      if (window2) {
        for (int oh = 0; oh < out.h; ++oh) {
          const float* go = g + int64_t{oh} * out.w;
          float* r0 = dst + int64_t{2 * oh} * in.w;
          float* r1 = r0 + in.w;
          int ow = vector_outputs;
          if (vector_outputs > 0) {
            for (int q = 0; q < vector_outputs / 16; ++q) codes[q] = static_cast<uint32_t>(indices.NextMany(16));
            kernels.max_pool_2x2_backward(codes, go, vector_outputs, r0, r1);
          }
          const int tail = out.w - ow;
          if (tail > 0 && kernels.pool_vector == 16) {
            // The row's last outputs through the vector kernel, on padded 16-output rows.
            alignas(64) float t0[32], t1[32], t_g[16] = {};
            std::copy(go + ow, go + out.w, t_g);
            const uint32_t tail_codes = static_cast<uint32_t>(indices.NextMany(tail));
            kernels.max_pool_2x2_backward(&tail_codes, t_g, 16, t0, t1);
            std::copy(t0, t0 + 2 * tail, r0 + 2 * ow);
            std::copy(t1, t1 + 2 * tail, r1 + 2 * ow);
            continue;
          }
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
