#pragma once
// Data parallelism for training: how a global batch is cut into shards, which ranks
// hold which shards, and the one reduction of their gradients, a sum in shard order.
//
// The order of a floating-point sum changes its bits, and MPI_Allreduce leaves its
// order to the implementation (and to the number of ranks). Here every element is
// summed as ((v_0 + v_1) + v_2) + ... over the shards, whichever rank holds a shard:
// with MPI as a reduce-scatter (each rank sums one slice of the vector over all shards,
// in shard order; MPI_Alltoallv) followed by an all-gather of the summed slices. So
// the result depends on the number of shards only, never on the number of ranks or
// threads: `--shards N` in one process gives the bits of `mpirun -n N`, and of
// `mpirun -n M --shards N` for any M dividing the work (M <= N). Each rank sends and
// receives about 2 (M-1)/M of the vector per sum, as a ring all-reduce does.

#include <cstdint>
#include <vector>

#include "core/util/mpi_world.h"

namespace nanotune::train {

// Shards [begin, end) of `shards` that rank `rank` of `ranks` holds: contiguous, in
// rank order, sizes differing by at most one. Throws std::invalid_argument when
// shards < ranks (a rank would have nothing to do).
struct ShardRange {
  int begin = 0;
  int end = 0;
  int count() const { return end - begin; }
};
ShardRange ShardsOfRank(int shards, int ranks, int rank);

// Rows [begin, end) of a batch of `rows` that shard `shard` of `shards` takes:
// contiguous, sizes differing by at most one (empty shards when rows < shards).
struct RowRange {
  int64_t begin = 0;
  int64_t end = 0;
  int64_t count() const { return end - begin; }
};
RowRange RowsOfShard(int64_t rows, int shards, int shard);

// The element-wise sum in shard order of `shards` vectors of `length` floats. `local`
// holds this rank's shards' vectors one after the other, in shard order (all of them
// when `world` is null). Every rank gets the same sum, with the same bits.
std::vector<float> SumInShardOrder(const std::vector<float>& local, int64_t length, int shards,
                                   const MpiWorld* world);

}  // namespace nanotune::train
