#include "core/nn/internal/conv2d.h"

#include <algorithm>
#include <cassert>
#include <vector>


#include "core/nn/internal/conv_kernels.h"
#include "core/nn/internal/kernel_table.h"
#include "core/nn/internal/parallel.h"
#include "core/nn/internal/reductions.h"

namespace nanotune::nn {
namespace {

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
  const KernelTable& kernels = Kernels();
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
                kernels.gather_even(src_row + 2 * valid.begin, valid.end - valid.begin, dst + valid.begin);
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
  const KernelTable& kernels = Kernels();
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
              kernels.add(src + valid.begin, valid.end - valid.begin, dst_row + valid.begin);
            } else {
              if (g.stride == 2) {
                kernels.scatter_add_even(src + valid.begin, valid.end - valid.begin, dst_row + 2 * valid.begin);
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

// Samples cut into chunks of about `target_columns` output pixels, whatever the thread
// count, and at least `min_chunks` per batch where it has as many samples. The
// backward's chunks are wider (its weight-gradient GEMMs reduce over the columns, and
// every chunk adds one more partial weight gradient to sum).
struct Chunking {
  int samples_per_chunk;
  int64_t chunks;
  Chunking(int batch, int64_t out_pixels, int64_t target_columns = 128, int min_chunks = 1)
      : samples_per_chunk(std::min(SamplesPerChunk(out_pixels, target_columns), std::max(1, batch / min_chunks))),
        chunks((batch + samples_per_chunk - 1) / samples_per_chunk) {}
  int begin(int64_t chunk) const { return static_cast<int>(chunk * samples_per_chunk); }
  int end(int64_t chunk, int batch) const {
    return std::min(batch, static_cast<int>((chunk + 1) * samples_per_chunk));
  }
};

// The backward's chunks of samples: GEMMs of about 512 columns, at least 4 chunks.
Chunking BackwardChunking(const ConvGeometry& g, int batch) { return Chunking(batch, g.out_pixels(), 512, 4); }

// One scratch buffer per thread, grown on demand and reused across calls.
Tensor::Storage& ThreadScratch(int slot, int64_t size) {
  thread_local Tensor::Storage buffers[2];
  Tensor::Storage& buffer = buffers[slot];
  if (static_cast<int64_t>(buffer.size()) < size) buffer.resize(size);
  return buffer;
}

// Whether the level's direct weight gradient runs this conv: every kernel row's taps
// (kw, ci) must fill whole vectors (all Frontnet convs but features.0, cin 1).
bool UsesDirectWeightGradient(const KernelTable& kernels, const ConvGeometry& g) {
  return kernels.wgrad_channels > 0 && (int64_t{g.k} * g.cin) % 16 == 0;
}

// Whether the level's pixel-lane weight gradient runs this conv
// (PixelLaneWeightGradient): one input channel, stride 2, output rows of whole vectors.
bool UsesPixelLaneWeightGradient(const KernelTable& kernels, const ConvGeometry& g) {
  return kernels.lane_wgrad_channels > 0 && g.cin == 1 && g.stride == 2 && g.wout % 16 == 0;
}

// The padding of dy that makes a stride-1 conv's input gradient a conv of dy: k - 1 - pad.
int TransposedPadding(const ConvGeometry& g) { return g.k - 1 - g.pad; }

// One dimension of a strided conv's input gradient, split by the phase p = i mod s
// of the input index i = s * m + p. The taps kh reaching i are those with
// i + pad - kh a multiple of s, from output o = (i + pad - kh) / s; in order of
// falling kh they read the consecutive outputs o = m + first, m + first + 1, ...
struct PhaseTaps {
  int extent;  // inputs of this phase: m < extent
  int count;   // taps reaching each of them
  int last;    // the largest such kh
  int first;   // output offset of tap `last`
};
PhaseTaps TapsOfPhase(int phase, int stride, int pad, int k, int in_size) {
  PhaseTaps t{(in_size - phase + stride - 1) / stride, 0, -1, 0};
  for (int kh = k - 1; kh >= 0; --kh) {
    if ((phase + pad - kh) % stride != 0) continue;
    if (t.count++ == 0) {
      t.last = kh;
      t.first = (phase + pad - kh) / stride;
    }
  }
  return t;
}

// The zero border of dy that the strided input gradient's reads need (its taps may
// reach outputs just outside the map), or -1 when some input is reached by no tap
// (kernel smaller than the stride: left to im2col + GEMM).
int StridedInputGradientPadding(const ConvGeometry& g) {
  int pad = 0;
  for (int dim = 0; dim < 2; ++dim) {
    const int in_size = dim == 0 ? g.hin : g.win, out_size = dim == 0 ? g.hout : g.wout;
    for (int phase = 0; phase < g.stride; ++phase) {
      const PhaseTaps t = TapsOfPhase(phase, g.stride, g.pad, g.k, in_size);
      if (t.extent <= 0) continue;
      if (t.count == 0) return -1;
      pad = std::max({pad, -t.first, t.extent - 1 + t.first + t.count - 1 - (out_size - 1)});
    }
  }
  return pad;
}

// Whether the input gradient runs on the direct tiles: above the portable level, a
// stride-1 conv's input gradient is itself a stride-1 conv (DirectInputGradient), and
// a strided one is s * s small stride-1 convs (StridedInputGradient).
bool UsesDirectInputGradient(const KernelTable& kernels, const ConvGeometry& g) {
  if (kernels.isa == Isa::kPortable) return false;
  return g.stride == 1 ? TransposedPadding(g) >= 0 : StridedInputGradientPadding(g) >= 0;
}

// The border of the pixel-major dy that DirectInputGradient or StridedInputGradient reads.
int InputGradientPadding(const ConvGeometry& g) {
  return g.stride == 1 ? TransposedPadding(g) : StridedInputGradientPadding(g);
}

// Packs the weights [ci][co][t_h][t_w] of the stride-1 conv of dy that gives the dx
// pixels of one phase pair, reached by the taps h x w (TapsOfPhase): weight[co][ci][kh][kw]
// at kh = h.last - s t_h, kw = w.last - s t_w. At stride 1 every tap reaches every
// pixel: the kernel flipped in space, with its channels swapped.
void PackTransposedWeights(const ConvGeometry& g, const float* weight, const PhaseTaps& h, const PhaseTaps& w,
                           int threads, PackedConvWeights* packed) {
  std::vector<int64_t> tap_offsets;
  for (int th = 0; th < h.count; ++th) {
    for (int tw = 0; tw < w.count; ++tw) tap_offsets.push_back((h.last - g.stride * th) * g.k + w.last - g.stride * tw);
  }
  // Output channel ci of the transposed conv reads input channel co.
  const int64_t taps = int64_t{g.k} * g.k;
  packed->Pack(g.cin, g.cout, h.count * w.count, weight, taps, g.cin * taps, tap_offsets.data(), threads);
}

// Offsets of the output rows' first pixels, for samples [0, batch) of `map` (hout rows
// per sample, `stride` input rows apart, starting `pad` rows and columns inside the
// border), from its sample 0's corner at (-pad, -pad).
void RowOffsets(const PixelMajorActivation& map, int batch, int rows, int stride, int pad,
                std::vector<int64_t>* offsets) {
  const float* const origin = map.at(0, -pad, -pad);
  offsets->resize(int64_t{batch} * rows);
  for (int n = 0; n < batch; ++n) {
    for (int r = 0; r < rows; ++r) (*offsets)[n * rows + r] = map.at(n, r * stride - pad, -pad) - origin;
  }
}

// dW [cout][cin][k][k] from the pixel-major output gradient and a pixel-major copy of
// x, in the level's tiles (WeightGradTileArgs). Why not im2col + GEMM: the copy of x
// into columns cost nearly as much as the GEMM, and a pixel-major input holds every
// kernel row's taps contiguously already. Each chunk of samples sums its pixels into
// its own partial, and the partials are added in chunk order: the same bits with 1
// or 2 threads.
// `padded`: the pixel-major input with the conv's zero border.
void DirectWeightGradient(const ConvGeometry& g, const Chunking& chunking, const PixelMajorActivation& padded,
                          const PixelMajorActivation& dy, int threads, float* dw) {
  const KernelTable& kernels = Kernels();
  const int batch = dy.batch();
  const int channels = kernels.wgrad_channels;
  const int64_t row_taps = int64_t{g.k} * g.cin;
  const int row_vectors = static_cast<int>(row_taps / 16);
  const int blocks = kernels.wgrad_blocks_for(row_vectors);
  const WeightGradKernel kernel = kernels.wgrad_kernel(blocks);
  assert(kernel != nullptr && row_vectors % blocks == 0 && channels <= PixelMajorActivation::kReadSlack);
  const int tiles_per_row = row_vectors / blocks;
  const int channel_blocks = (g.cout + channels - 1) / channels;
  const int64_t patch = g.patch();
  const int64_t weight_size = g.cout * patch;

  // (Reused across calls. The workers must see them through the pointers below, not
  // as their own thread_locals.)
  assert(padded.pad() == g.pad && padded.batch() == batch);
  thread_local std::vector<int64_t> x_row_buffer, dy_row_buffer;
  thread_local Tensor::Storage partial_buffer;
  RowOffsets(padded, batch, g.hout, g.stride, g.pad, &x_row_buffer);
  RowOffsets(dy, batch, g.hout, 1, 0, &dy_row_buffer);
  const float* const x_origin = padded.at(0, -g.pad, -g.pad);
  const float* const dy_origin = dy.at(0, 0, 0);
  const int64_t* const x_rows = x_row_buffer.data();
  const int64_t* const dy_rows = dy_row_buffer.data();
  const int64_t x_row_stride = padded.row_stride();
  if (static_cast<int64_t>(partial_buffer.size()) < chunking.chunks * weight_size) {
    partial_buffer.resize(chunking.chunks * weight_size);
  }
  // partial [chunk][cout][kh][kw][ci]: the taps in the input's order.
  float* const partial = partial_buffer.data();
  ParallelFor(chunking.chunks * channel_blocks, threads, [&](int64_t task) {
    const int64_t chunk = task / channel_blocks;
    const int co = static_cast<int>(task % channel_blocks) * channels;
    const int64_t first_row = int64_t{chunking.begin(chunk)} * g.hout;
    const int rows = (chunking.end(chunk, batch) - chunking.begin(chunk)) * g.hout;
    for (int kh = 0; kh < g.k; ++kh) {
      for (int t = 0; t < tiles_per_row; ++t) {
        const int64_t tap = kh * row_taps + int64_t{t} * 16 * blocks;
        kernel({x_origin + kh * x_row_stride + t * 16 * blocks, x_rows + first_row, int64_t{g.stride} * g.cin,
                dy_origin + co, dy_rows + first_row, g.cout, rows, g.wout,
                partial + chunk * weight_size + co * patch + tap, patch, std::min(channels, g.cout - co)});
      }
    }
  });
  // Per output channel: the chunks' partials added in chunk order into chunk 0's,
  // then [kh][kw][ci] -> [ci][kh][kw].
  const int taps = g.k * g.k;
  ParallelFor(g.cout, threads, [&](int64_t co) {
    float* sum = partial + co * patch;
    for (int64_t c = 1; c < chunking.chunks; ++c) kernels.add(sum + c * weight_size, patch, sum);
    float* dst = dw + co * patch;
    for (int t = 0; t < taps; ++t) {
      for (int ci = 0; ci < g.cin; ++ci) dst[int64_t{ci} * taps + t] = sum[int64_t{t} * g.cin + ci];
    }
  });
}

// Rows of a one-input-channel, stride-2 input split into their even and odd columns
// for the pixel-lane kernels, zero-padded, so that tap kw of 16 neighbouring output
// pixels is 16 contiguous floats: iw = 2 ow - pad + kw = 2 (ow + q) + r is element
// ow + q + base of phase r.
struct SplitRows {
  explicit SplitRows(const ConvGeometry& g)
      : base((g.pad + 1) / 2),  // -floor(-pad / 2)
        // Elements per phase: at least every one a tap reads (the + 1 covers
        // pad > k - 1, where the division rounds the wrong way).
        phase_size(g.wout + base + (g.k - 1 - g.pad) / 2 + 1),
        row(2 * phase_size),
        tap_offsets(g.k) {
    for (int kw = 0; kw < g.k; ++kw) {
      const int d = kw - g.pad;
      const int r = ((d % 2) + 2) % 2, q = (d - r) / 2;
      tap_offsets[kw] = r * phase_size + q + base;
    }
  }
  // The hin rows of one sample's map (hin x win floats) -> dst, `row` floats each.
  void Split(const ConvGeometry& g, const float* map, float* dst) const {
    const KernelTable& kernels = Kernels();
    for (int ih = 0; ih < g.hin; ++ih, dst += row) {
      const float* src = map + int64_t{ih} * g.win;
      float* phase = dst;
      for (int r = 0; r < 2; ++r, phase += phase_size) {
        // Element j holds column 2 (j - base) + r: j in [base, end) inside the row.
        const int64_t end = std::min<int64_t>(phase_size, base + (g.win - r + 1) / 2);
        std::fill(phase, phase + base, 0.0f);
        kernels.gather_even(src + r, static_cast<int>(end - base), phase + base);
        std::fill(phase + end, phase + phase_size, 0.0f);
      }
    }
  }
  int base;
  int64_t phase_size;
  int64_t row;
  std::vector<int64_t> tap_offsets;
};

// Whether the level's pixel-lane forward runs this conv (PixelLaneConvForward): one
// input channel, stride 2, output rows of whole vectors.
bool UsesPixelLaneConv(const KernelTable& kernels, const ConvGeometry& g) {
  return kernels.lane_conv_channels > 0 && g.cin == 1 && g.stride == 2 && g.wout % 16 == 0;
}

// y = epilogue(conv(x) + bias), channel-major, for a stride-2 conv with one input
// channel (features.0 in training: its 48 x 80 x 32 output goes to batch norm), with
// pixels in the lanes: no pixel-major copy of x and no transpose of y, which the
// direct tiles need. Each output is summed over (kh, kw) in order, as in the direct
// tiles, whatever the thread count.
// With `consume`, each sample's output goes to a per-thread buffer and then to
// consume, instead of into y.
void PixelLaneConvForward(const ConvGeometry& g, const float* weight, const float* bias,
                          const ConvEpilogue& epilogue, const BatchActivation& x, BatchActivation* y,
                          int threads, const SampleConsumer* consume = nullptr) {
  const KernelTable& kernels = Kernels();
  const int batch = x.batch();
  if (consume == nullptr) y->Resize(batch, {g.cout, g.hout, g.wout});
  const SplitRows split_rows(g);
  thread_local std::vector<float> scale_buffer, shift_buffer, zero_buffer;
  scale_buffer.resize(g.cout);
  shift_buffer.resize(g.cout);
  FoldEpilogue(epilogue, bias, g.cout, scale_buffer.data(), shift_buffer.data());
  zero_buffer.assign(split_rows.row, 0.0f);  // the rows above and below the map
  // (The workers see the thread_locals through these.)
  const float* const scale = scale_buffer.data();
  const float* const shift = shift_buffer.data();
  const float* const zero_row = zero_buffer.data();
  const int vectors = g.wout / 16;
  ParallelFor(batch, threads, [&](int64_t n) {
    float* split = ThreadScratch(0, g.hin * split_rows.row).data();
    split_rows.Split(g, x.data() + n * g.in_pixels(), split);
    float* const out = consume ? ThreadScratch(1, g.cout * g.out_pixels()).data() : y->data() + n * g.out_pixels();
    const int64_t channel_stride = consume ? g.out_pixels() : y->per_channel();
    const float* rows[16];
    assert(g.k <= 16);
    for (int oh = 0; oh < g.hout; ++oh) {
      for (int v0 = 0; v0 < vectors; v0 += kernels.lane_conv_vectors) {
        const int count = std::min(kernels.lane_conv_vectors, vectors - v0);
        for (int kh = 0; kh < g.k; ++kh) {
          const int ih = g.stride * oh - g.pad + kh;
          rows[kh] = (ih < 0 || ih >= g.hin ? zero_row : split + ih * split_rows.row) + 16 * v0;
        }
        for (int co = 0; co < g.cout; co += kernels.lane_conv_channels) {
          const int channels = std::min(kernels.lane_conv_channels, g.cout - co);
          const PixelLaneConvKernel kernel = kernels.lane_conv_kernel(channels, count);
          assert(kernel != nullptr);
          kernel({rows, split_rows.tap_offsets.data(), g.k, weight + int64_t{co} * g.k * g.k, scale + co,
                  shift + co, epilogue.relu, out + co * channel_stride + int64_t{oh} * g.wout + 16 * v0,
                  channel_stride});
        }
      }
    }
    if (consume) (*consume)(static_cast<int>(n), out, channel_stride);
  });
}

// dW [cout][1][k][k] of a stride-2 conv with one input channel (features.0: 25 taps of
// one float each, which fill no vector in DirectWeightGradient), from the
// channel-major x and dy with 16 pixels in the lanes, on split rows (SplitRows). Each
// chunk of samples sums its pixels into its own 16-lane partials; the partials are
// added in chunk order and then lane by lane: the same bits with 1 or 2 threads.
constexpr int kMaxLaneTile = 4 * kMaxPixelLaneTaps * 16;  // floats of the largest level's tile
// With `produce`, each chunk's dy is written by produce into a per-thread buffer
// first (dy is then not read).
void PixelLaneWeightGradient(const ConvGeometry& g, const Chunking& chunking, const BatchActivation& x,
                             const BatchActivation& dy, int threads, float* dw,
                             const SampleProducer* produce = nullptr) {
  const KernelTable& kernels = Kernels();
  const int batch = x.batch();
  const SplitRows split_rows(g);
  const int64_t lanes_per_channel = int64_t{g.k} * g.k * 16;
  const int64_t partial_size = g.cout * lanes_per_channel;
  thread_local Tensor::Storage partial_buffer;
  if (static_cast<int64_t>(partial_buffer.size()) < chunking.chunks * partial_size) {
    partial_buffer.resize(chunking.chunks * partial_size);
  }
  float* const partial = partial_buffer.data();  // [chunk][co][kh][kw][16]
  const int64_t* const offsets = split_rows.tap_offsets.data();
  ParallelFor(chunking.chunks, threads, [&](int64_t chunk) {
    const int n0 = chunking.begin(chunk), n1 = chunking.end(chunk, batch);
    const int samples = n1 - n0;
    // dy of the chunk's samples, channels dy_channel apart.
    const float* dy_chunk;
    int64_t dy_channel;
    if (produce != nullptr) {
      dy_channel = int64_t{samples} * g.out_pixels();
      float* buffer = ThreadScratch(1, g.cout * dy_channel).data();
      for (int n = n0; n < n1; ++n) (*produce)(n, buffer + (n - n0) * g.out_pixels(), dy_channel);
      dy_chunk = buffer;
    } else {
      dy_chunk = dy.data() + n0 * g.out_pixels();
      dy_channel = dy.per_channel();
    }
    // The chunk's input rows, split: row (n - n0) * hin + ih.
    float* split = ThreadScratch(0, samples * g.hin * split_rows.row).data();
    for (int n = n0; n < n1; ++n) {
      split_rows.Split(g, x.data() + n * g.in_pixels(), split + int64_t{n - n0} * g.hin * split_rows.row);
    }
    std::vector<const float*> x_rows, dy_rows, group_dy_rows;
    for (int kh = 0; kh < g.k; ++kh) {
      // The output rows whose input row ih = 2 oh - pad + kh lies inside the map
      // (dy_rows: their channel 0).
      x_rows.clear();
      dy_rows.clear();
      for (int n = n0; n < n1; ++n) {
        for (int oh = 0; oh < g.hout; ++oh) {
          const int ih = g.stride * oh - g.pad + kh;
          if (ih < 0 || ih >= g.hin) continue;
          x_rows.push_back(split + (int64_t{n - n0} * g.hin + ih) * split_rows.row);
          dy_rows.push_back(dy_chunk + (n - n0) * g.out_pixels() + int64_t{oh} * g.wout);
        }
      }
      for (int co = 0; co < g.cout; co += kernels.lane_wgrad_channels) {
        const int channels = std::min(kernels.lane_wgrad_channels, g.cout - co);
        group_dy_rows.resize(dy_rows.size());
        for (size_t i = 0; i < dy_rows.size(); ++i) group_dy_rows[i] = dy_rows[i] + co * dy_channel;
        for (int kw = 0; kw < g.k; kw += kernels.lane_wgrad_taps) {
          const int taps = std::min(kernels.lane_wgrad_taps, g.k - kw);
          const PixelLaneWeightGradKernel kernel = kernels.lane_wgrad_kernel(channels, taps);
          assert(kernel != nullptr);
          // (The tile's lanes [c][t][16] go to a scratch block, then to [co][kh][kw].)
          alignas(64) float lanes[kMaxLaneTile];
          assert(channels * taps * 16 <= kMaxLaneTile);
          kernel({x_rows.data(), offsets + kw, group_dy_rows.data(), dy_channel, static_cast<int>(x_rows.size()),
                  g.wout, lanes});
          float* out = partial + chunk * partial_size;
          for (int c = 0; c < channels; ++c) {
            for (int t = 0; t < taps; ++t) {
              const float* src = lanes + (c * taps + t) * 16;
              std::copy(src, src + 16, out + (co + c) * lanes_per_channel + (int64_t{kh} * g.k + kw + t) * 16);
            }
          }
        }
      }
    }
  });
  // Per output channel and tap: the chunks' lanes added in chunk order, then the lanes.
  ParallelFor(g.cout, threads, [&](int64_t co) {
    float* sum = partial + co * lanes_per_channel;
    for (int64_t c = 1; c < chunking.chunks; ++c) {
      kernels.add(sum + c * partial_size, lanes_per_channel, sum);
    }
    for (int t = 0; t < g.k * g.k; ++t) {
      float total = 0.0f;
      for (int l = 0; l < 16; ++l) total += sum[t * 16 + l];
      dw[co * g.k * g.k + t] = total;
    }
  });
}

// dx of a stride-1 conv as the direct convolution of dy (padded by k - 1 - pad) with
// the weights flipped in space and with input and output channels swapped: the
// forward's fast kernels, with no col2im and no zeroing of dx.
void DirectInputGradient(const LayerSpec& spec, const float* weight, const PixelMajorActivation& dy,
                         BatchActivation* dx, int threads) {
  const ConvGeometry g = GeometryOf(spec);
  LayerSpec transposed;
  transposed.kind = LayerKind::kConv2d;
  transposed.input = spec.output;
  transposed.output = spec.input;
  transposed.kernel = g.k;
  transposed.padding = TransposedPadding(g);
  assert(g.stride == 1 && dy.pad() == transposed.padding);
  thread_local PackedConvWeights packed;
  PackTransposedWeights(g, weight, TapsOfPhase(0, 1, g.pad, g.k, g.hin), TapsOfPhase(0, 1, g.pad, g.k, g.win),
                        threads, &packed);
  DirectConv(transposed, packed, nullptr, {}, dy, dx, threads);
}

// dx of a conv of stride s >= 2 from dy (pixel-major, padded by
// StridedInputGradientPadding). The dx pixels (s m + ph, s m' + pw) of one phase pair
// (ph, pw) are reached by the same taps of the kernel, a taps_h x taps_w piece of it,
// reading dy pixels (m + first_h .., m' + first_w ..): a small stride-1 convolution of
// dy whose output pixels lie s apart in dx. Each piece runs on the forward's tiles,
// whose output pointers may go anywhere, into a pixel-major dx; so no GEMM, no col2im
// and no zeroing, and the MACs are the conv's own (no zeros inserted into dy). Every
// dx value is one dot product in a fixed order: the same bits with 1 or 2 threads.
void StridedInputGradient(const ConvGeometry& g, const float* weight, const PixelMajorActivation& dy,
                          BatchActivation* dx, int threads) {
  const KernelTable& kernels = Kernels();
  const int batch = dy.batch();
  struct Piece {
    int phase_h, phase_w;
    PhaseTaps h, w;
    PackedConvWeights weights;
    TilePlan plan;
    int64_t tiles_per_task;
  };
  thread_local std::vector<Piece> pieces;
  thread_local std::vector<float> ones, zeros;
  thread_local PixelMajorActivation dx_pm;
  pieces.resize(int64_t{g.stride} * g.stride);
  int64_t tasks = 0;
  for (int ph = 0; ph < g.stride; ++ph) {
    for (int pw = 0; pw < g.stride; ++pw) {
      Piece& piece = pieces[ph * g.stride + pw];
      piece.phase_h = ph;
      piece.phase_w = pw;
      piece.h = TapsOfPhase(ph, g.stride, g.pad, g.k, g.hin);
      piece.w = TapsOfPhase(pw, g.stride, g.pad, g.k, g.win);
      const int64_t units = int64_t{batch} * std::max(0, piece.h.extent) * std::max(0, piece.w.extent);
      piece.plan = {1, 0};
      piece.tiles_per_task = 1;
      if (units == 0) continue;  // (a map one pixel high or wide)
      const int taps = piece.h.count * piece.w.count;
      PackTransposedWeights(g, weight, piece.h, piece.w, threads, &piece.weights);
      piece.plan = BalancedTiles(units, kernels.max_tile_units(piece.weights.blocks(), 1));
      // Tasks of about 256k multiply-adds, whatever the thread count.
      const int64_t tile_macs = int64_t{piece.plan.tile_units} * taps * g.cout * g.cin;
      piece.tiles_per_task = std::max<int64_t>(1, (int64_t{1} << 18) / std::max<int64_t>(1, tile_macs));
      tasks += (piece.plan.tiles + piece.tiles_per_task - 1) / piece.tiles_per_task;
    }
  }
  const int group_channels = 16 * kernels.blocks_for(g.cin);  // every piece's
  const int64_t epilogue_size = int64_t{(g.cin + group_channels - 1) / group_channels} * group_channels;
  ones.assign(epilogue_size, 1.0f);
  zeros.assign(epilogue_size, 0.0f);
  dx_pm.Resize(batch, {g.cin, g.hin, g.win}, 0);
  // (The workers see the thread_locals through these.)
  const Piece* const piece_list = pieces.data();
  const float* const scale = ones.data();
  const float* const shift = zeros.data();
  PixelMajorActivation* const out_map = &dx_pm;
  ParallelFor(tasks, threads, [&](int64_t task) {
    const Piece* piece = piece_list;
    for (;; ++piece) {
      const int64_t piece_tasks = (piece->plan.tiles + piece->tiles_per_task - 1) / piece->tiles_per_task;
      if (task < piece_tasks) break;
      task -= piece_tasks;
    }
    const PackedConvWeights& weights = piece->weights;
    const int units_per_sample = piece->h.extent * piece->w.extent;
    const int64_t units = int64_t{batch} * units_per_sample;
    const int tile_units = piece->plan.tile_units;
    const int64_t tile_end = std::min(piece->plan.tiles, (task + 1) * piece->tiles_per_task);
    const float* in[kMaxTilePixels];
    float* out[kMaxTilePixels];
    assert(tile_units <= kMaxTilePixels);
    for (int64_t t = task * piece->tiles_per_task; t < tile_end; ++t) {
      const int64_t first = t * tile_units;
      const int count = static_cast<int>(std::min<int64_t>(tile_units, units - first));
      for (int u = 0; u < count; ++u) {
        const int64_t unit = first + u;
        const int n = static_cast<int>(unit / units_per_sample);
        const int m = static_cast<int>(unit % units_per_sample / piece->w.extent);
        const int mw = static_cast<int>(unit % piece->w.extent);
        in[u] = dy.at(n, m + piece->h.first, mw + piece->w.first);
        out[u] = out_map->at(n, g.stride * m + piece->phase_h, g.stride * mw + piece->phase_w);
      }
      const TileKernel kernel = kernels.tile_kernel(weights.blocks(), 1, count);
      assert(kernel != nullptr);
      for (int gr = 0; gr < weights.groups(); ++gr) {
        const int c0 = gr * weights.group_channels();
        kernel({in, out, weights.group(gr), scale + c0, shift + c0, dy.row_stride(), piece->h.count,
                piece->w.count * g.cout, std::min(weights.group_channels(), g.cin - c0), false});
        for (int u = 0; u < count; ++u) out[u] += weights.group_channels();
      }
    }
  });
  ToChannelMajor(dx_pm, dx, threads);
}

}  // namespace

void ConvForward(const LayerSpec& spec, const float* weight, const float* bias,
                 const BatchActivation& x, BatchActivation* y, int threads,
                 const ConvEpilogue& epilogue, PixelMajorActivation* padded_input) {
  const KernelTable& kernels = Kernels();
  const ConvGeometry g = GeometryOf(spec);
  if (UsesPixelLaneConv(kernels, g)) {
    PixelLaneConvForward(g, weight, bias, epilogue, x, y, threads);
    return;
  }
  if (kernels.isa != Isa::kPortable) {
    // The direct kernels (conv_kernels.h) beat im2col + GEMM at every Frontnet shape
    // once the tiles are SIMD; the portable level keeps im2col + Eigen's SSE2 GEMM.
    thread_local PixelMajorActivation scratch;
    thread_local PackedConvWeights packed;
    PixelMajorActivation& padded = padded_input != nullptr ? *padded_input : scratch;
    // (A parallel region costs more than the copy of a small input.)
    ToPixelMajor(x, spec.padding, &padded, x.size() >= (int64_t{1} << 16) ? threads : 1);
    packed.Pack(spec, weight, threads);
    DirectConv(spec, packed, bias, epilogue, padded, y, threads);
    return;
  }
  const int batch = x.batch();
  y->Resize(batch, spec.output);
  const Chunking chunking(batch, g.out_pixels());
  const int64_t y_channel = y->per_channel();
  ParallelFor(chunking.chunks, threads, [&](int64_t chunk) {
    const int n0 = chunking.begin(chunk);
    const int n1 = chunking.end(chunk, batch);
    const int64_t cols = (n1 - n0) * g.out_pixels();
    float* col = ThreadScratch(0, g.patch() * cols).data();
    Im2Col(g, x, n0, n1, col);
    float* out = y->data() + n0 * g.out_pixels();
    // out [cout, cols] = w [cout, patch] * col [patch, cols]
    kernels.gemm({g.cout, static_cast<int>(cols), static_cast<int>(g.patch()), weight, g.patch(), false, col, cols,
                  false, out, y_channel});
    if (bias == nullptr && epilogue.scale == nullptr && epilogue.shift == nullptr && !epilogue.relu) {
      return;
    }
    for (int co = 0; co < g.cout; ++co) {
      float* row = out + co * y_channel;
      const float scale = epilogue.scale ? epilogue.scale[co] : 1.0f;
      const float shift = (epilogue.shift ? epilogue.shift[co] : 0.0f) + (bias ? bias[co] * scale : 0.0f);
      if (epilogue.relu) {
        for (int64_t i = 0; i < cols; ++i) {
          const float v = row[i] * scale + shift;
          row[i] = v < 0.0f ? 0.0f : v;  // NaN stays NaN, as ONNX defines Relu
        }
      } else {
        for (int64_t i = 0; i < cols; ++i) row[i] = row[i] * scale + shift;
      }
    }
  });
}

Conv2d::Conv2d(const LayerSpec& spec, LayerParameters* params) : Layer(spec, params) {
  assert(spec.kind == LayerKind::kConv2d && params != nullptr);
}

bool Conv2d::KeepsPaddedInput() const {
  const KernelTable& kernels = Kernels();
  const ConvGeometry g = GeometryOf(spec_);
  // The forward's direct path (ConvForward) and the direct weight gradient.
  return needs_.weight_grad && kernels.isa != Isa::kPortable && !UsesPixelLaneConv(kernels, g) &&
         UsesDirectWeightGradient(kernels, g);
}

void Conv2d::Forward(const BatchActivation& x, BatchActivation* y, const LayerContext& ctx) {
  const bool keep = ctx.training && KeepsPaddedInput();
  if (!keep) padded_input_ = PixelMajorActivation();
  ConvForward(spec_, params_->weight.data(), spec_.has_bias ? params_->bias.data() : nullptr, x, y,
              ctx.threads, {}, keep ? &padded_input_ : nullptr);
}

bool Conv2d::RunsBySample() const {
  const KernelTable& kernels = Kernels();
  const ConvGeometry g = GeometryOf(spec_);
  return UsesPixelLaneConv(kernels, g) && !needs_.input_grad && !(needs_.bias_grad && spec_.has_bias) &&
         (!needs_.weight_grad || UsesPixelLaneWeightGradient(kernels, g));
}

void Conv2d::ForwardBySample(const BatchActivation& x, const LayerContext& ctx, const SampleConsumer& consume) {
  assert(RunsBySample());
  PixelLaneConvForward(GeometryOf(spec_), params_->weight.data(), spec_.has_bias ? params_->bias.data() : nullptr, {},
                       x, nullptr, ctx.threads, &consume);
}

void Conv2d::BackwardBySample(const BatchActivation& x, int batch, const SampleProducer& produce,
                              const LayerContext& ctx) {
  assert(RunsBySample() && x.batch() == batch);
  if (!needs_.weight_grad) return;
  const ConvGeometry g = GeometryOf(spec_);
  static const BatchActivation kNone;
  weight_grad_.Resize(params_->weight.shape());
  PixelLaneWeightGradient(g, BackwardChunking(g, batch), x, kNone, ctx.threads, weight_grad_.data(), &produce);
}

void Conv2d::Backward(const BatchActivation& x, const BatchActivation& dy, BatchActivation* dx,
                      const LayerContext& ctx) {
  const ConvGeometry g = GeometryOf(spec_);
  const int batch = dy.batch();
  const Chunking chunking = BackwardChunking(g, batch);
  const int64_t dy_channel = dy.per_channel();
  const KernelTable& kernels = Kernels();
  const bool direct_weight_grad = needs_.weight_grad && UsesDirectWeightGradient(kernels, g);
  const bool lane_weight_grad = needs_.weight_grad && !direct_weight_grad && UsesPixelLaneWeightGradient(kernels, g);
  const bool direct_input_grad = needs_.input_grad && dx != nullptr && UsesDirectInputGradient(kernels, g);
  // What is left for im2col + GEMM (and col2im) below.
  const bool weight_grad = needs_.weight_grad && !direct_weight_grad && !lane_weight_grad;
  const bool input_grad = needs_.input_grad && dx != nullptr && !direct_input_grad;
  assert((!needs_.weight_grad || (KeepsPaddedInput() ? padded_input_.batch() : x.batch()) == batch) &&
         "weight gradient needs the forward input");
  if (direct_weight_grad || direct_input_grad) {
    thread_local PixelMajorActivation dy_pm;
    ToPixelMajor(dy, direct_input_grad ? InputGradientPadding(g) : 0, &dy_pm, ctx.threads);
    if (direct_weight_grad) {
      weight_grad_.Resize(params_->weight.shape());
      const PixelMajorActivation* padded = &padded_input_;
      if (!KeepsPaddedInput()) {
        thread_local PixelMajorActivation converted;
        ToPixelMajor(x, g.pad, &converted, ctx.threads);
        padded = &converted;
      }
      DirectWeightGradient(g, chunking, *padded, dy_pm, ctx.threads, weight_grad_.data());
    }
    if (direct_input_grad && g.stride == 1) {
      DirectInputGradient(spec_, params_->weight.data(), dy_pm, dx, ctx.threads);
    } else if (direct_input_grad) {
      StridedInputGradient(g, params_->weight.data(), dy_pm, dx, ctx.threads);
    }
  }
  if (lane_weight_grad) {
    weight_grad_.Resize(params_->weight.shape());
    PixelLaneWeightGradient(g, chunking, x, dy, ctx.threads, weight_grad_.data());
  }
  if (input_grad) {
    dx->Resize(batch, spec_.input);
    dx->SetZero();
  }
  // Partial weight gradients per chunk, summed in chunk order below (determinism).
  const int64_t weight_size = g.cout * g.patch();
  // (Reused across calls: the GEMMs overwrite every value, so no zeroing.)
  thread_local Tensor::Storage partial_buffer;
  if (weight_grad && static_cast<int64_t>(partial_buffer.size()) < chunking.chunks * weight_size) {
    partial_buffer.resize(chunking.chunks * weight_size);
  }
  float* const partial = partial_buffer.data();
  const float* w = params_->weight.data();
  ParallelFor(weight_grad || input_grad ? chunking.chunks : 0, ctx.threads, [&](int64_t chunk) {
    const int n0 = chunking.begin(chunk);
    const int n1 = chunking.end(chunk, batch);
    const int cols = static_cast<int>((n1 - n0) * g.out_pixels());
    const int patch = static_cast<int>(g.patch());
    const float* dout = dy.data() + n0 * g.out_pixels();  // [cout, cols], rows dy_channel apart
    if (weight_grad) {
      float* col = ThreadScratch(0, g.patch() * cols).data();
      Im2Col(g, x, n0, n1, col);
      // partial [cout, patch] = dout [cout, cols] * col [patch, cols]^T
      kernels.gemm({g.cout, patch, cols, dout, dy_channel, false, col, cols, true,
                    partial + chunk * weight_size, patch});
    }
    if (input_grad) {
      float* dcol = ThreadScratch(1, g.patch() * cols).data();
      // dcol [patch, cols] = w [cout, patch]^T * dout [cout, cols]
      kernels.gemm({patch, cols, g.cout, w, patch, true, dout, dy_channel, false, dcol, cols});
      Col2ImAdd(g, dcol, n0, n1, dx);
    }
  });
  if (weight_grad) {
    weight_grad_.Resize(params_->weight.shape());
    std::copy(partial, partial + weight_size, weight_grad_.data());
    for (int64_t c = 1; c < chunking.chunks; ++c) {
      kernels.add(partial + c * weight_size, weight_size, weight_grad_.data());
    }
  }
  if (needs_.bias_grad && spec_.has_bias) {
    bias_grad_.Resize(params_->bias.shape());
    for (int co = 0; co < g.cout; ++co) {
      bias_grad_[co] = static_cast<float>(Sum(dy.channel(co), dy_channel));
    }
  }
}

}  // namespace nanotune::nn
