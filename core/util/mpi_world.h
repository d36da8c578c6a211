#pragma once
// Open MPI for the whole project, in one place: `mpirun -n N nanotune ...` or `srun`
// under Slurm. MPI is opened only when a launcher started the process, so a plain
// `nanotune ...` never touches MPI and needs none. Only mpi_world.cc includes <mpi.h>;
// the sweeps (core/experiments/mpi_ranks.h), data-parallel pretraining
// (core/train/shard_sum.h) and the parallel world (core/sim/preset_ranks.h) all go
// through this class.

#include <cstdint>
#include <memory>
#include <optional>
#include <string>
#include <utility>
#include <vector>

namespace nanotune {

// Whether this build has MPI (CMake found it).
bool BuiltWithMpi();

// Whether an MPI launcher (mpirun/mpiexec, srun with PMI or PMIx) started this process,
// read from the variables launchers set (OMPI_COMM_WORLD_SIZE, PMIX_RANK, PMI_SIZE).
bool LaunchedByMpi();

class MpiWorld {
 public:
  // MPI_COMM_WORLD when LaunchedByMpi(), nullptr otherwise. MPI is initialised by the
  // first call and finalised when the last holder drops it. Throws std::runtime_error
  // when a launcher started the process but this build has no MPI (N copies would each
  // run everything and write the same files).
  static std::shared_ptr<MpiWorld> OpenIfLaunched();

  ~MpiWorld();
  MpiWorld(const MpiWorld&) = delete;
  MpiWorld& operator=(const MpiWorld&) = delete;

  int rank() const { return rank_; }
  int size() const { return size_; }

  // Collective: every rank gets rank 0's values.
  void Broadcast(std::vector<int64_t>& values) const;
  void Broadcast(std::string& bytes) const;

  // Collective: every rank gets every rank's values, concatenated in rank order.
  std::vector<double> AllGather(const std::vector<double>& mine) const;
  std::vector<float> AllGather(const std::vector<float>& mine) const;

  // Collective: rank r sends send[offsets_to[d] .. offsets_to[d] + counts_to[d]) to each
  // rank d and receives what each rank sent it, concatenated in rank order (MPI_Alltoallv).
  // counts_from[s] is what rank s sends here.
  std::vector<float> AllToAll(const std::vector<float>& send, const std::vector<int>& counts_to,
                              const std::vector<int>& counts_from) const;

  // Point to point, blocking until MPI took the bytes (a bounded memory for streams).
  void Send(int destination, int tag, const std::string& bytes) const;
  std::string Receive(int source, int tag) const;

  // A message of `tag` from any rank without waiting for it to be taken: kept alive
  // until Finish(). ReceiveAny returns (source, bytes) if one has arrived (`wait`: block
  // until one does).
  void SendWithoutWaiting(int destination, int tag, std::string bytes);
  std::optional<std::pair<int, std::string>> ReceiveAny(int tag, bool wait) const;
  // Collective: completes this rank's SendWithoutWaiting and waits for every rank.
  void Finish();
  void Barrier() const;

  // Ends every rank's process (a failure on one rank must not leave the others waiting).
  [[noreturn]] void Abort(int exit_code) const;

 private:
  MpiWorld();
  struct Pending;

  int rank_ = 0;
  int size_ = 1;
  std::unique_ptr<Pending> pending_;
};

}  // namespace nanotune
