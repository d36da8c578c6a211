#pragma once
// Deterministic parallel loops. Work is always cut into the same chunks, whatever
// the thread count; threads only decide who runs which chunk. Results that combine
// chunks (weight gradients, sums) are reduced afterwards in chunk order, so the
// same inputs give the same bits with 1 or 2 threads.

#include <algorithm>
#include <cstdint>

#include <omp.h>

namespace nanotune::nn {

template <typename Fn>
void ParallelFor(int64_t count, int threads, const Fn& fn) {
  if (threads <= 1 || count <= 1) {
    for (int64_t i = 0; i < count; ++i) fn(i);
    return;
  }
#pragma omp parallel for schedule(dynamic, 1) num_threads(threads)
  for (int64_t i = 0; i < count; ++i) fn(i);
}

// Index of the calling thread inside ParallelFor (0 outside), for per-thread scratch.
inline int CurrentThread() { return omp_get_thread_num(); }

// Samples per chunk for a layer whose output has `pixels` values per channel per
// sample: about `target_columns` GEMM columns, at least one sample.
inline int SamplesPerChunk(int64_t pixels, int64_t target_columns = 128) {
  return static_cast<int>(std::max<int64_t>(1, target_columns / std::max<int64_t>(1, pixels)));
}

}  // namespace nanotune::nn
