#pragma once
// A preset file rendered over MPI ranks (`mpirun -n N nanotune simulate --preset ...`):
// segment i (a room and a person) is rendered by rank i mod N, and rank 0, the only
// writer, appends the segments in order as they arrive, so the log has the same bytes
// as one process's (every segment is seeded by its own spec, whoever renders it).
// Sends block until rank 0 takes the segment, so no rank holds more than the segment it
// renders and the one it hands over.

#include <functional>
#include <string>

#include "core/sim/simulator.h"
#include "core/util/mpi_world.h"

namespace nanotune::sim {

// WritePresetFile over `world`'s ranks (or in this process when `world` is null or has
// one rank). Collective: every rank calls it with the same file. Rank 0 writes `path`
// and returns the samples without their images; the others return an empty flight.
// `progress` is called on rank 0.
data::Flight WritePresetFileOverRanks(const PresetFile& file, const std::string& path, const MpiWorld* world,
                                      const std::function<void(FlightSpec&)>& adjust = {},
                                      const ProgressCallback& progress = {});

// A flight's samples as bytes and back (the MPI message of a rendered segment).
std::string EncodeSamples(const data::Flight& flight);
data::Flight DecodeSamples(const std::string& bytes, const std::string& name);

}  // namespace nanotune::sim
