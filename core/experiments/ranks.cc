#include "core/experiments/ranks.h"

#include <algorithm>
#include <cassert>
#include <numeric>

namespace nanotune::experiments {

std::vector<int> AssignRuns(const std::vector<double>& costs, int ranks) {
  assert(ranks >= 1);
  std::vector<size_t> order(costs.size());
  std::iota(order.begin(), order.end(), size_t{0});
  std::stable_sort(order.begin(), order.end(), [&](size_t a, size_t b) { return costs[a] > costs[b]; });
  std::vector<double> load(static_cast<size_t>(ranks), 0.0);
  std::vector<int> owner(costs.size(), 0);
  for (size_t run : order) {
    const int rank = static_cast<int>(std::min_element(load.begin(), load.end()) - load.begin());
    owner[run] = rank;
    load[static_cast<size_t>(rank)] += costs[run];
  }
  return owner;
}

}  // namespace nanotune::experiments
