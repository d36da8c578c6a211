// The portable level's kernels (kernel_table.h): plain C++ for baseline x86-64 (SSE2,
// as the compiler vectorises it) or any other CPU. These are also the reference the
// other levels' tests compare against.
#define Eigen nanotune_eigen_portable
#include "core/nn/internal/gemm_impl.h"
#include "core/nn/internal/channel_kernels_impl.h"

#include <cstdint>
#include <cstring>

#include "core/nn/internal/conv_tile_impl.h"
#include "core/nn/internal/kernel_table.h"

namespace nanotune::nn {
namespace {

struct PortableOps {
  struct Vec {
    float lane[16];
  };
  static Vec Zero() { return Vec{}; }
  static Vec Load(const float* p) {
    Vec v;
    std::memcpy(v.lane, p, sizeof v.lane);
    return v;
  }
  static Vec Broadcast(const float* p) {
    Vec v;
    for (float& x : v.lane) x = *p;
    return v;
  }
  static Vec MulAdd(Vec a, Vec b, Vec c) {
    for (int i = 0; i < 16; ++i) c.lane[i] += a.lane[i] * b.lane[i];
    return c;
  }
  static Vec Max(Vec a, Vec b) {
    for (int i = 0; i < 16; ++i) a.lane[i] = a.lane[i] > b.lane[i] ? a.lane[i] : b.lane[i];
    return a;
  }
  static Vec ClampAtZero(Vec a) { return Max(Zero(), a); }  // NaN stays NaN
  static void Store(float* p, Vec v, int lanes) {
    if (lanes > 0) std::memcpy(p, v.lane, (lanes < 16 ? lanes : 16) * sizeof(float));
  }
  static constexpr int MaxTileUnits(int blocks, int window_pixels) { return WideTileUnits(blocks, window_pixels); }
};
using Tiles = ConvTiles<PortableOps>;

void Transpose(const float* src, int64_t src_stride, int rows, int cols, float* dst, int64_t dst_stride) {
  for (int i = 0; i < rows; ++i) {
    for (int j = 0; j < cols; ++j) dst[j * dst_stride + i] = src[i * src_stride + j];
  }
}

void GatherEven(const float* src, int count, float* dst) {
  for (int i = 0; i < count; ++i) dst[i] = src[2 * i];
}

void ScatterAddEven(const float* src, int count, float* dst) {
  for (int i = 0; i < count; ++i) dst[2 * i] += src[i];
}

void PackPositive(const float* values, int64_t count, uint64_t* mask) {
  for (int64_t i = 0; i < count; i += 64) {
    uint64_t word = 0;
    const int64_t len = count - i < 64 ? count - i : 64;
    for (int64_t b = 0; b < len; ++b) word |= static_cast<uint64_t>(values[i + b] > 0.0f) << b;
    mask[i >> 6] = word;
  }
}

void ApplyMask(const uint64_t* mask, const float* in, float scale, int64_t count, float* out) {
  for (int64_t i = 0; i < count; ++i) out[i] = ((mask[i >> 6] >> (i & 63)) & 1) ? in[i] * scale : 0.0f;
}

constexpr KernelTable MakeTable() {
  KernelTable table = EigenKernelTable();
  table.isa = Isa::kPortable;
  table.blocks_for = &WideBlocksFor;
  table.max_tile_units = &Tiles::MaxUnits;
  table.tile_kernel = &Tiles::For;
  table.transpose = &Transpose;
  table.gather_even = &GatherEven;
  table.scatter_add_even = &ScatterAddEven;
  table.pack_positive = &PackPositive;
  table.apply_mask = &ApplyMask;
  table.pool_vector = 0;  // MaxPool2d's scalar loop
  table.max_pool_2x2 = nullptr;
  table.affine_max_pool_2x2 = nullptr;
  table.max_pool_2x2_backward = nullptr;
  return table;
}
constexpr KernelTable kTable = MakeTable();

}  // namespace

const KernelTable& PortableKernelTable() { return kTable; }

}  // namespace nanotune::nn
