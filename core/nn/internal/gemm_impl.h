#pragma once
// Eigen's float GEMM over GemmArgs (kernel_table.h), compiled by each level's unit
// for its SIMD. Eigen picks its packets at compile time, so an AVX-512 unit must not
// share Eigen's (inline, template) code with the baseline units: the level units
// define `Eigen` to a name of their own before including this header, which puts
// this copy of Eigen in its own namespace. Include only from kernels_<level>.cc.

// Our ParallelFor is the only parallelism (and keeps results thread-count independent).
#define EIGEN_DONT_PARALLELIZE
#include <Eigen/Core>

#include "core/nn/internal/kernel_table.h"

namespace nanotune::nn {
namespace {

void EigenGemm(const GemmArgs& g) {
  using RowMatrix = Eigen::Matrix<float, Eigen::Dynamic, Eigen::Dynamic, Eigen::RowMajor>;
  using Map = Eigen::Map<RowMatrix, 0, Eigen::OuterStride<>>;
  using ConstMap = Eigen::Map<const RowMatrix, 0, Eigen::OuterStride<>>;
  Map c(g.c, g.m, g.n, Eigen::OuterStride<>(g.ldc));
  const ConstMap a(g.a, g.transpose_a ? g.k : g.m, g.transpose_a ? g.m : g.k, Eigen::OuterStride<>(g.lda));
  const ConstMap b(g.b, g.transpose_b ? g.n : g.k, g.transpose_b ? g.k : g.n, Eigen::OuterStride<>(g.ldb));
  if (g.transpose_a && g.transpose_b) {
    c.noalias() = a.transpose() * b.transpose();
  } else if (g.transpose_a) {
    c.noalias() = a.transpose() * b;
  } else if (g.transpose_b) {
    c.noalias() = a * b.transpose();
  } else {
    c.noalias() = a * b;
  }
}

}  // namespace
}  // namespace nanotune::nn
