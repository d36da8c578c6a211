#pragma once
// How an experiment's independent runs are spread over processes (MPI ranks): the
// runner (core/experiments/runner.h) plans on every rank, rank 0 decides which runs are
// pending and every rank takes its share; results travel to rank 0, which alone writes
// results.csv, the summaries and the figures. Every run is seeded from its own
// (seed, subject, fold), so which rank runs it does not change a bit of its result.
// The MPI implementation is core/experiments/mpi_ranks.h; a runner without Ranks is
// the single-process case.

#include <cstdint>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace nanotune::experiments {

class Ranks {
 public:
  virtual ~Ranks() = default;
  virtual int rank() const = 0;
  virtual int size() const = 0;

  // Collective: every rank gets rank 0's `values`.
  virtual void Broadcast(std::vector<int64_t>& values) = 0;
  // A rank other than 0 hands one run's result (`run`: its index; `text`: its rows) to
  // rank 0 without waiting for rank 0 to take it.
  virtual void SendToRoot(int64_t run, std::string text) = 0;
  // Rank 0: a result sent by another rank, if one has arrived (`wait`: block until one
  // does).
  virtual std::optional<std::pair<int64_t, std::string>> ReceiveResult(bool wait) = 0;
  // Collective: completes this rank's sends and waits for every rank.
  virtual void Finish() = 0;
  // Ends every rank's process (a failure on one rank must not leave the others waiting).
  [[noreturn]] virtual void Abort(int exit_code) = 0;
};

// Which rank runs each run: `costs[k]` is run k's expected cost; runs are dealt in
// decreasing cost to the least loaded rank (lowest rank on ties), so the ranks finish
// close together. Deterministic: every rank computes the same assignment.
std::vector<int> AssignRuns(const std::vector<double>& costs, int ranks);

}  // namespace nanotune::experiments
