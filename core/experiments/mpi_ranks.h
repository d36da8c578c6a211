#pragma once
// Ranks over MPI (Open MPI): `mpirun -n N nanotune experiment ...` or `srun` under
// Slurm, through the project's one MPI wrapper (core/util/mpi_world.h). MPI is opened
// only when a launcher started the process, so the plain `nanotune experiment ...`
// never touches MPI and needs none.

#include <memory>

#include "core/experiments/ranks.h"
#include "core/util/mpi_world.h"

namespace nanotune::experiments {

// Opens MPI and returns this process's Ranks when LaunchedByMpi(), nullptr otherwise;
// destroying it closes MPI (unless another holder of the MpiWorld keeps it open).
// Throws std::runtime_error when a launcher started the process but this build has no
// MPI (N copies would each run everything and write the same files).
std::unique_ptr<Ranks> StartMpiIfLaunched();

}  // namespace nanotune::experiments
