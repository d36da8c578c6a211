#pragma once
// Ranks over MPI (Open MPI): `mpirun -n N nanotune experiment ...` or `srun` under
// Slurm. MPI is opened only when a launcher started the process, so the plain
// `nanotune experiment ...` never touches MPI and needs none.

#include <memory>

#include "core/experiments/ranks.h"

namespace nanotune::experiments {

// Whether this build has MPI (CMake found it).
bool BuiltWithMpi();

// Whether an MPI launcher (mpirun/mpiexec, srun with PMI or PMIx) started this process,
// read from the variables launchers set (OMPI_COMM_WORLD_SIZE, PMIX_RANK, PMI_SIZE).
bool LaunchedByMpi();

// Opens MPI and returns this process's Ranks when LaunchedByMpi(), nullptr otherwise;
// destroying it closes MPI. Throws std::runtime_error when a launcher started the
// process but this build has no MPI (N copies would each run everything and write the
// same files).
std::unique_ptr<Ranks> StartMpiIfLaunched();

}  // namespace nanotune::experiments
