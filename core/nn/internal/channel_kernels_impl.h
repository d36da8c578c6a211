#pragma once
// The long per-channel loops of batch norm and the reductions of reductions.h,
// written once with Eigen arrays and compiled by each level's unit for its SIMD
// (Eigen picks its packets at compile time). Include only from kernels_<level>.cc,
// after gemm_impl.h (which includes this level's renamed copy of Eigen): the
// functions are in an anonymous namespace, local to the including unit.

#include <cstdint>

#include <Eigen/Core>

#include "core/nn/internal/kernel_table.h"

namespace nanotune::nn {
namespace {

using FloatArray = Eigen::Map<const Eigen::ArrayXf>;

// sum over blocks of kReductionBlock values of block_sum(offset, length), in double.
template <typename BlockFn>
double BlockedSum(int64_t n, const BlockFn& block_sum) {
  double total = 0.0;
  for (int64_t i = 0; i < n; i += kReductionBlock) {
    total += static_cast<double>(block_sum(i, n - i < kReductionBlock ? n - i : kReductionBlock));
  }
  return total;
}

double SumKernel(const float* x, int64_t n) {
  return BlockedSum(n, [x](int64_t i, int64_t len) { return FloatArray(x + i, len).sum(); });
}

double SumSquaredDeviationsKernel(const float* x, float c, int64_t n) {
  return BlockedSum(n, [x, c](int64_t i, int64_t len) { return (FloatArray(x + i, len) - c).square().sum(); });
}

double SumProductDeviationsKernel(const float* g, const float* x, float c, int64_t n) {
  return BlockedSum(n, [g, x, c](int64_t i, int64_t len) {
    return (FloatArray(g + i, len) * (FloatArray(x + i, len) - c)).sum();
  });
}

void AffineKernel(const float* in, float scale, float shift, bool relu, int64_t n, float* out) {
  Eigen::Map<Eigen::ArrayXf> y(out, n);
  if (relu) {
    y = (FloatArray(in, n) * scale + shift).max(0.0f);
  } else {
    y = FloatArray(in, n) * scale + shift;
  }
}

void BatchNormInputGradKernel(const BatchNormGradArgs& a, float* g) {
  Eigen::Map<Eigen::ArrayXf> grad(g, a.count);
  grad = a.scale * (grad - a.mean_g - ((FloatArray(a.x, a.count) - a.mean) * a.invstd) * a.mean_g_xhat);
}

void AddKernel(const float* src, int64_t n, float* dst) { Eigen::Map<Eigen::ArrayXf>(dst, n) += FloatArray(src, n); }

void ScaleKernel(float scale, int64_t n, float* values) { Eigen::Map<Eigen::ArrayXf>(values, n) *= scale; }

// A table with the entries every level fills from this header and gemm_impl.h (the
// rest null, for the level to fill).
constexpr KernelTable EigenKernelTable() {
  KernelTable table{};
  table.gemm = &EigenGemm;
  table.sum = &SumKernel;
  table.sum_squared_deviations = &SumSquaredDeviationsKernel;
  table.sum_product_deviations = &SumProductDeviationsKernel;
  table.affine = &AffineKernel;
  table.batch_norm_input_grad = &BatchNormInputGradKernel;
  table.scale = &ScaleKernel;
  table.add = &AddKernel;
  return table;
}

}  // namespace
}  // namespace nanotune::nn
