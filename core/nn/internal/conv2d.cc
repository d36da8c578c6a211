#include "core/nn/internal/conv2d.h"

#include <algorithm>
#include <cassert>

#include <Eigen/Core>

#if defined(__AVX512F__)
#include <immintrin.h>
#endif

#include "core/nn/internal/conv_kernels.h"
#include "core/nn/internal/parallel.h"
#include "core/nn/internal/reductions.h"

namespace nanotune::nn {
namespace {

using RowMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
using RowMap = Eigen::Map<RowMatrix>;
using ConstRowMap = Eigen::Map<const RowMatrix>;
using StridedRowMap = Eigen::Map<RowMatrix, 0, Eigen::OuterStride<>>;
using ConstStridedRowMap = Eigen::Map<const RowMatrix, 0, Eigen::OuterStride<>>;

struct ConvGeometry {
  int cin, hin, win, cout, hout, wout, k, stride, pad;
  int64_t in_pixels() const { return int64_t{hin} * win; }
  int64_t out_pixels() const { return int64_t{hout} * wout; }
  int64_t patch() const { return int64_t{cin} * k * k; }
};

ConvGeometry GeometryOf(const LayerSpec& spec) {
  return {spec.input.c, spec.input.h, spec.input.w, spec.output.c, spec.output.h, spec.output.w,
          spec.kernel,  spec.stride,  spec.padding};
}

// dst[i] = src[2 i] for i < count: stride-2 im2col rows, 16 at a time.
inline void GatherEven(const float* src, int count, float* dst) {
  int i = 0;
#if defined(__AVX512F__)
  const __m512i even = _mm512_set_epi32(30, 28, 26, 24, 22, 20, 18, 16, 14, 12, 10, 8, 6, 4, 2, 0);
  // The last vector reads src[2 i + 31]; stop while that stays inside the row.
  for (; i + 16 < count; i += 16) {
    _mm512_storeu_ps(dst + i, _mm512_permutex2var_ps(_mm512_loadu_ps(src + 2 * i), even,
                                                     _mm512_loadu_ps(src + 2 * i + 16)));
  }
#endif
  for (; i < count; ++i) dst[i] = src[2 * i];
}

// dst[2 i] += src[i] for i < count: stride-2 col2im rows, 16 at a time.
inline void ScatterAddEven(const float* src, int count, float* dst) {
  int i = 0;
#if defined(__AVX512F__)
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
#endif
  for (; i < count; ++i) dst[2 * i] += src[i];
}

// Output columns ow whose input column iw = ow * stride - pad + kw lies inside [0, win).
struct ValidRange {
  int begin, end;
};
ValidRange ValidColumns(int kw, int stride, int pad, int win, int wout) {
  // iw >= 0  <=>  ow >= ceil((pad - kw) / stride);  iw < win  <=>  ow <= (win - 1 + pad - kw) / stride
  const int lo_num = pad - kw;
  const int begin = lo_num <= 0 ? 0 : (lo_num + stride - 1) / stride;
  const int hi_num = win - 1 + pad - kw;
  const int end = hi_num < 0 ? 0 : std::min(wout, hi_num / stride + 1);
  return {std::min(begin, end), end};
}

// Samples [n0, n1) of x -> col [patch, (n1-n0) * out_pixels], row-major.
void Im2Col(const ConvGeometry& g, const BatchActivation& x, int n0, int n1, float* col) {
  const int64_t cols = (n1 - n0) * g.out_pixels();
  const int64_t x_channel = x.per_channel();
  for (int ci = 0; ci < g.cin; ++ci) {
    for (int kh = 0; kh < g.k; ++kh) {
      for (int kw = 0; kw < g.k; ++kw) {
        const ValidRange valid = ValidColumns(kw, g.stride, g.pad, g.win, g.wout);
        float* dst = col + ((int64_t{ci} * g.k + kh) * g.k + kw) * cols;
        for (int n = n0; n < n1; ++n) {
          const float* src = x.data() + ci * x_channel + n * g.in_pixels();
          for (int oh = 0; oh < g.hout; ++oh, dst += g.wout) {
            const int ih = oh * g.stride - g.pad + kh;
            if (ih < 0 || ih >= g.hin) {
              std::fill(dst, dst + g.wout, 0.0f);
              continue;
            }
            const float* src_row = src + int64_t{ih} * g.win + (kw - g.pad);
            std::fill(dst, dst + valid.begin, 0.0f);
            if (g.stride == 1) {
              std::copy(src_row + valid.begin, src_row + valid.end, dst + valid.begin);
            } else {
              if (g.stride == 2) {
                GatherEven(src_row + 2 * valid.begin, valid.end - valid.begin, dst + valid.begin);
              } else {
                for (int ow = valid.begin; ow < valid.end; ++ow) dst[ow] = src_row[ow * g.stride];
              }
            }
            std::fill(dst + valid.end, dst + g.wout, 0.0f);
          }
        }
      }
    }
  }
}

// dx[samples n0..n1) += col2im(dcol). dx must be zero there beforehand.
void Col2ImAdd(const ConvGeometry& g, const float* dcol, int n0, int n1, BatchActivation* dx) {
  const int64_t cols = (n1 - n0) * g.out_pixels();
  const int64_t x_channel = dx->per_channel();
  for (int ci = 0; ci < g.cin; ++ci) {
    for (int kh = 0; kh < g.k; ++kh) {
      for (int kw = 0; kw < g.k; ++kw) {
        const ValidRange valid = ValidColumns(kw, g.stride, g.pad, g.win, g.wout);
        const float* src = dcol + ((int64_t{ci} * g.k + kh) * g.k + kw) * cols;
        for (int n = n0; n < n1; ++n) {
          float* dst = dx->data() + ci * x_channel + n * g.in_pixels();
          for (int oh = 0; oh < g.hout; ++oh, src += g.wout) {
            const int ih = oh * g.stride - g.pad + kh;
            if (ih < 0 || ih >= g.hin) continue;
            float* dst_row = dst + int64_t{ih} * g.win + (kw - g.pad);
            if (g.stride == 1) {
              for (int ow = valid.begin; ow < valid.end; ++ow) dst_row[ow] += src[ow];
            } else {
              if (g.stride == 2) {
                ScatterAddEven(src + valid.begin, valid.end - valid.begin, dst_row + 2 * valid.begin);
              } else {
                for (int ow = valid.begin; ow < valid.end; ++ow) dst_row[ow * g.stride] += src[ow];
              }
            }
          }
        }
      }
    }
  }
}

struct Chunking {
  int samples_per_chunk;
  int64_t chunks;
  Chunking(int batch, int64_t out_pixels)
      : samples_per_chunk(SamplesPerChunk(out_pixels)),
        chunks((batch + samples_per_chunk - 1) / samples_per_chunk) {}
  int begin(int64_t chunk) const { return static_cast<int>(chunk * samples_per_chunk); }
  int end(int64_t chunk, int batch) const {
    return std::min(batch, static_cast<int>((chunk + 1) * samples_per_chunk));
  }
};

// One scratch buffer per thread, grown on demand and reused across calls.
Tensor::Storage& ThreadScratch(int slot, int64_t size) {
  thread_local Tensor::Storage buffers[2];
  Tensor::Storage& buffer = buffers[slot];
  if (static_cast<int64_t>(buffer.size()) < size) buffer.resize(size);
  return buffer;
}

}  // namespace

void ConvForward(const LayerSpec& spec, const float* weight, const float* bias,
                 const BatchActivation& x, BatchActivation* y, int threads,
                 const ConvEpilogue& epilogue) {
#if defined(__AVX512F__)
  // The direct kernels (conv_kernels.h) beat im2col + GEMM at every Frontnet shape.
  {
    thread_local PixelMajorActivation padded;
    thread_local PackedConvWeights packed;
    // (A parallel region costs more than the copy for all but the largest inputs.)
    ToPixelMajor(x, spec.padding, &padded, x.size() >= (int64_t{1} << 18) ? threads : 1);
    packed.Pack(spec, weight);
    DirectConv(spec, packed, bias, epilogue, padded, y, threads);
    return;
  }
#endif
  const ConvGeometry g = GeometryOf(spec);
  const int batch = x.batch();
  y->Resize(batch, spec.output);
  const Chunking chunking(batch, g.out_pixels());
  const int64_t y_channel = y->per_channel();
  ConstRowMap w(weight, g.cout, g.patch());
  ParallelFor(chunking.chunks, threads, [&](int64_t chunk) {
    const int n0 = chunking.begin(chunk);
    const int n1 = chunking.end(chunk, batch);
    const int64_t cols = (n1 - n0) * g.out_pixels();
    float* col = ThreadScratch(0, g.patch() * cols).data();
    Im2Col(g, x, n0, n1, col);
    StridedRowMap out(y->data() + n0 * g.out_pixels(), g.cout, cols, Eigen::OuterStride<>(y_channel));
    out.noalias() = w * ConstRowMap(col, g.patch(), cols);
    if (bias == nullptr && epilogue.scale == nullptr && epilogue.shift == nullptr && !epilogue.relu) {
      return;
    }
    for (int co = 0; co < g.cout; ++co) {
      float* row = out.row(co).data();
      const float scale = epilogue.scale ? epilogue.scale[co] : 1.0f;
      const float shift = (epilogue.shift ? epilogue.shift[co] : 0.0f) + (bias ? bias[co] * scale : 0.0f);
      if (epilogue.relu) {
        for (int64_t i = 0; i < cols; ++i) row[i] = std::max(0.0f, row[i] * scale + shift);
      } else {
        for (int64_t i = 0; i < cols; ++i) row[i] = row[i] * scale + shift;
      }
    }
  });
}

Conv2d::Conv2d(const LayerSpec& spec, LayerParameters* params) : Layer(spec, params) {
  assert(spec.kind == LayerKind::kConv2d && params != nullptr);
}

void Conv2d::Forward(const BatchActivation& x, BatchActivation* y, const LayerContext& ctx) {
  ConvForward(spec_, params_->weight.data(), spec_.has_bias ? params_->bias.data() : nullptr, x, y,
              ctx.threads);
}

void Conv2d::Backward(const BatchActivation& x, const BatchActivation& dy, BatchActivation* dx,
                      const LayerContext& ctx) {
  const ConvGeometry g = GeometryOf(spec_);
  const int batch = dy.batch();
  const Chunking chunking(batch, g.out_pixels());
  const int64_t dy_channel = dy.per_channel();
  const bool weight_grad = needs_.weight_grad;
  const bool input_grad = needs_.input_grad && dx != nullptr;
  assert((!weight_grad || x.batch() == batch) && "weight gradient needs the forward input");
  if (input_grad) {
    dx->Resize(batch, spec_.input);
    dx->SetZero();
  }
  // Partial weight gradients per chunk, summed in chunk order below (determinism).
  std::vector<RowMatrix> partial(weight_grad ? chunking.chunks : 0);
  ConstRowMap w(params_->weight.data(), g.cout, g.patch());
  ParallelFor(chunking.chunks, ctx.threads, [&](int64_t chunk) {
    const int n0 = chunking.begin(chunk);
    const int n1 = chunking.end(chunk, batch);
    const int64_t cols = (n1 - n0) * g.out_pixels();
    ConstStridedRowMap dout(dy.data() + n0 * g.out_pixels(), g.cout, cols,
                            Eigen::OuterStride<>(dy_channel));
    if (weight_grad) {
      float* col = ThreadScratch(0, g.patch() * cols).data();
      Im2Col(g, x, n0, n1, col);
      partial[chunk].noalias() = dout * ConstRowMap(col, g.patch(), cols).transpose();
    }
    if (input_grad) {
      float* dcol = ThreadScratch(1, g.patch() * cols).data();
      RowMap dcol_map(dcol, g.patch(), cols);
      dcol_map.noalias() = w.transpose() * dout;
      Col2ImAdd(g, dcol, n0, n1, dx);
    }
  });
  if (weight_grad) {
    weight_grad_.Resize(params_->weight.shape());
    RowMap dw(weight_grad_.data(), g.cout, g.patch());
    dw = partial[0];
    for (int64_t c = 1; c < chunking.chunks; ++c) dw += partial[c];
  }
  if (needs_.bias_grad && spec_.has_bias) {
    bias_grad_.Resize(params_->bias.shape());
    for (int co = 0; co < g.cout; ++co) {
      bias_grad_[co] = static_cast<float>(Sum(dy.channel(co), dy_channel));
    }
  }
}

}  // namespace nanotune::nn
