#include "core/train/shard_sum.h"

#include <cassert>
#include <stdexcept>
#include <string>

namespace nanotune::train {
namespace {

// Contiguous near-equal parts: part k of `parts` over [0, total).
int64_t PartBegin(int64_t total, int64_t parts, int64_t k) { return total * k / parts; }

// out[i] = ((v_0[i] + v_1[i]) + ...) over `count` vectors of `length` floats at `vectors`.
void SumVectorsInOrder(const float* vectors, int64_t length, int count, float* out) {
  for (int64_t i = 0; i < length; ++i) out[i] = vectors[i];
  for (int k = 1; k < count; ++k) {
    const float* v = vectors + k * length;
    for (int64_t i = 0; i < length; ++i) out[i] += v[i];
  }
}

}  // namespace

ShardRange ShardsOfRank(int shards, int ranks, int rank) {
  if (ranks < 1 || shards < ranks) {
    throw std::invalid_argument("data-parallel training needs at least one shard per rank: " +
                                std::to_string(shards) + " shards over " + std::to_string(ranks) +
                                " ranks (give --shards >= the number of ranks)");
  }
  assert(rank >= 0 && rank < ranks);
  return {static_cast<int>(PartBegin(shards, ranks, rank)), static_cast<int>(PartBegin(shards, ranks, rank + 1))};
}

RowRange RowsOfShard(int64_t rows, int shards, int shard) {
  assert(shards >= 1 && shard >= 0 && shard < shards);
  return {PartBegin(rows, shards, shard), PartBegin(rows, shards, shard + 1)};
}

std::vector<float> SumInShardOrder(const std::vector<float>& local, int64_t length, int shards,
                                   const MpiWorld* world) {
  std::vector<float> sum(static_cast<size_t>(length));
  if (world == nullptr || world->size() == 1) {
    if (static_cast<int64_t>(local.size()) != length * shards) {
      throw std::invalid_argument("SumInShardOrder: " + std::to_string(local.size()) + " floats for " +
                                  std::to_string(shards) + " shards of " + std::to_string(length));
    }
    SumVectorsInOrder(local.data(), length, shards, sum.data());
    return sum;
  }
  const int ranks = world->size();
  const ShardRange mine = ShardsOfRank(shards, ranks, world->rank());
  if (static_cast<int64_t>(local.size()) != length * mine.count()) {
    throw std::invalid_argument("SumInShardOrder: this rank's vectors do not match its shards");
  }
  // Reduce-scatter: rank d sums slice d of the vector over every shard. It receives
  // the slices rank by rank, and the ranks hold consecutive shards, so what arrives is
  // in shard order.
  std::vector<float> send;
  send.reserve(local.size());
  std::vector<int> counts_to(ranks), counts_from(ranks);
  for (int d = 0; d < ranks; ++d) {
    const int64_t begin = PartBegin(length, ranks, d), end = PartBegin(length, ranks, d + 1);
    for (int s = 0; s < mine.count(); ++s) {
      const float* v = local.data() + s * length;
      send.insert(send.end(), v + begin, v + end);
    }
    counts_to[d] = static_cast<int>((end - begin) * mine.count());
  }
  const int64_t slice_begin = PartBegin(length, ranks, world->rank());
  const int64_t slice = PartBegin(length, ranks, world->rank() + 1) - slice_begin;
  for (int r = 0; r < ranks; ++r) counts_from[r] = static_cast<int>(slice * ShardsOfRank(shards, ranks, r).count());
  const std::vector<float> slices = world->AllToAll(send, counts_to, counts_from);
  std::vector<float> my_sum(static_cast<size_t>(slice));
  SumVectorsInOrder(slices.data(), slice, shards, my_sum.data());
  // All-gather: the summed slices, in rank order, are the whole vector.
  sum = world->AllGather(my_sum);
  assert(static_cast<int64_t>(sum.size()) == length);
  return sum;
}

}  // namespace nanotune::train
