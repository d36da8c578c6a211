#include "core/util/mpi_world.h"

#include <cstdlib>
#include <deque>
#include <limits>
#include <mutex>
#include <stdexcept>

#if NANOTUNE_HAVE_MPI
#include <mpi.h>
#endif

namespace nanotune {
namespace {

bool HasVariable(const char* name) {
  const char* value = std::getenv(name);
  return value != nullptr && *value != '\0';
}

#if NANOTUNE_HAVE_MPI
int CheckedCount(size_t count) {
  if (count > static_cast<size_t>(std::numeric_limits<int>::max())) {
    throw std::runtime_error("MPI: a message of " + std::to_string(count) + " elements is beyond MPI's int count");
  }
  return static_cast<int>(count);
}

std::vector<int> Offsets(const std::vector<int>& counts) {
  std::vector<int> offsets(counts.size(), 0);
  for (size_t k = 1; k < counts.size(); ++k) offsets[k] = offsets[k - 1] + counts[k - 1];
  return offsets;
}

template <typename T>
std::vector<T> AllGatherOf(const std::vector<T>& mine, MPI_Datatype type, int size) {
  const int count = CheckedCount(mine.size());
  std::vector<int> counts(static_cast<size_t>(size));
  MPI_Allgather(&count, 1, MPI_INT, counts.data(), 1, MPI_INT, MPI_COMM_WORLD);
  const std::vector<int> offsets = Offsets(counts);
  std::vector<T> all(static_cast<size_t>(offsets.back() + counts.back()));
  MPI_Allgatherv(mine.data(), count, type, all.data(), counts.data(), offsets.data(), type, MPI_COMM_WORLD);
  return all;
}
#endif

}  // namespace

bool BuiltWithMpi() {
#if NANOTUNE_HAVE_MPI
  return true;
#else
  return false;
#endif
}

bool LaunchedByMpi() {
  return HasVariable("OMPI_COMM_WORLD_SIZE") || HasVariable("PMIX_RANK") || HasVariable("PMI_SIZE") ||
         HasVariable("PMI_RANK");
}

#if NANOTUNE_HAVE_MPI
struct MpiWorld::Pending {
  std::deque<std::string> outbox;  // a deque: growing it never moves a buffer MPI holds
  std::vector<MPI_Request> requests;
};

MpiWorld::MpiWorld() : pending_(std::make_unique<Pending>()) {
  int initialized = 0;
  MPI_Initialized(&initialized);
  if (!initialized) MPI_Init(nullptr, nullptr);
  MPI_Comm_rank(MPI_COMM_WORLD, &rank_);
  MPI_Comm_size(MPI_COMM_WORLD, &size_);
}

MpiWorld::~MpiWorld() {
  int finalized = 0;
  MPI_Finalized(&finalized);
  if (!finalized) MPI_Finalize();
}

std::shared_ptr<MpiWorld> MpiWorld::OpenIfLaunched() {
  if (!LaunchedByMpi()) return nullptr;
  // One world per process: MPI cannot be initialised again once finalised.
  static std::mutex mutex;
  static std::weak_ptr<MpiWorld> open;
  std::lock_guard<std::mutex> lock(mutex);
  std::shared_ptr<MpiWorld> world = open.lock();
  if (!world) {
    world = std::shared_ptr<MpiWorld>(new MpiWorld());
    open = world;
  }
  return world;
}

void MpiWorld::Broadcast(std::vector<int64_t>& values) const {
  int64_t count = static_cast<int64_t>(values.size());
  MPI_Bcast(&count, 1, MPI_INT64_T, 0, MPI_COMM_WORLD);
  values.resize(static_cast<size_t>(count));
  if (count > 0) MPI_Bcast(values.data(), CheckedCount(values.size()), MPI_INT64_T, 0, MPI_COMM_WORLD);
}

void MpiWorld::Broadcast(std::string& bytes) const {
  int64_t count = static_cast<int64_t>(bytes.size());
  MPI_Bcast(&count, 1, MPI_INT64_T, 0, MPI_COMM_WORLD);
  bytes.resize(static_cast<size_t>(count));
  if (count > 0) MPI_Bcast(bytes.data(), CheckedCount(bytes.size()), MPI_BYTE, 0, MPI_COMM_WORLD);
}

std::vector<double> MpiWorld::AllGather(const std::vector<double>& mine) const {
  return AllGatherOf(mine, MPI_DOUBLE, size_);
}

std::vector<float> MpiWorld::AllGather(const std::vector<float>& mine) const {
  return AllGatherOf(mine, MPI_FLOAT, size_);
}

std::vector<float> MpiWorld::AllToAll(const std::vector<float>& send, const std::vector<int>& counts_to,
                                      const std::vector<int>& counts_from) const {
  if (static_cast<int>(counts_to.size()) != size_ || static_cast<int>(counts_from.size()) != size_) {
    throw std::invalid_argument("MPI AllToAll: one count per rank expected");
  }
  const std::vector<int> send_offsets = Offsets(counts_to);
  const std::vector<int> receive_offsets = Offsets(counts_from);
  std::vector<float> received(static_cast<size_t>(receive_offsets.back() + counts_from.back()));
  MPI_Alltoallv(send.data(), counts_to.data(), send_offsets.data(), MPI_FLOAT, received.data(), counts_from.data(),
                receive_offsets.data(), MPI_FLOAT, MPI_COMM_WORLD);
  return received;
}

void MpiWorld::Send(int destination, int tag, const std::string& bytes) const {
  MPI_Send(bytes.data(), CheckedCount(bytes.size()), MPI_BYTE, destination, tag, MPI_COMM_WORLD);
}

std::string MpiWorld::Receive(int source, int tag) const {
  MPI_Status status;
  MPI_Probe(source, tag, MPI_COMM_WORLD, &status);
  int bytes = 0;
  MPI_Get_count(&status, MPI_BYTE, &bytes);
  std::string message(static_cast<size_t>(bytes), '\0');
  MPI_Recv(message.data(), bytes, MPI_BYTE, source, tag, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
  return message;
}

void MpiWorld::SendWithoutWaiting(int destination, int tag, std::string bytes) {
  std::string& message = pending_->outbox.emplace_back(std::move(bytes));
  MPI_Request request;
  MPI_Isend(message.data(), CheckedCount(message.size()), MPI_BYTE, destination, tag, MPI_COMM_WORLD, &request);
  pending_->requests.push_back(request);
}

std::optional<std::pair<int, std::string>> MpiWorld::ReceiveAny(int tag, bool wait) const {
  MPI_Status status;
  if (wait) {
    MPI_Probe(MPI_ANY_SOURCE, tag, MPI_COMM_WORLD, &status);
  } else {
    int arrived = 0;
    MPI_Iprobe(MPI_ANY_SOURCE, tag, MPI_COMM_WORLD, &arrived, &status);
    if (!arrived) return std::nullopt;
  }
  return std::make_pair(status.MPI_SOURCE, Receive(status.MPI_SOURCE, tag));
}

void MpiWorld::Finish() {
  std::vector<MPI_Request>& requests = pending_->requests;
  if (!requests.empty()) MPI_Waitall(static_cast<int>(requests.size()), requests.data(), MPI_STATUSES_IGNORE);
  requests.clear();
  pending_->outbox.clear();
  Barrier();
}

void MpiWorld::Barrier() const { MPI_Barrier(MPI_COMM_WORLD); }

void MpiWorld::Abort(int exit_code) const {
  MPI_Abort(MPI_COMM_WORLD, exit_code);
  std::_Exit(exit_code);
}

#else  // !NANOTUNE_HAVE_MPI: OpenIfLaunched never makes a world, so no method is reached.

struct MpiWorld::Pending {};
MpiWorld::MpiWorld() = default;
MpiWorld::~MpiWorld() = default;

std::shared_ptr<MpiWorld> MpiWorld::OpenIfLaunched() {
  if (!LaunchedByMpi()) return nullptr;
  throw std::runtime_error(
      "this process was started by an MPI launcher, but this nanotune was built without MPI; install Open MPI "
      "(scripts/install_deps.sh) and rebuild, or run nanotune without mpirun");
}

void MpiWorld::Broadcast(std::vector<int64_t>&) const {}
void MpiWorld::Broadcast(std::string&) const {}
std::vector<double> MpiWorld::AllGather(const std::vector<double>& mine) const { return mine; }
std::vector<float> MpiWorld::AllGather(const std::vector<float>& mine) const { return mine; }
std::vector<float> MpiWorld::AllToAll(const std::vector<float>& send, const std::vector<int>&,
                                      const std::vector<int>&) const {
  return send;
}
void MpiWorld::Send(int, int, const std::string&) const {}
std::string MpiWorld::Receive(int, int) const { return {}; }
void MpiWorld::SendWithoutWaiting(int, int, std::string) {}
std::optional<std::pair<int, std::string>> MpiWorld::ReceiveAny(int, bool) const { return std::nullopt; }
void MpiWorld::Finish() {}
void MpiWorld::Barrier() const {}
void MpiWorld::Abort(int exit_code) const { std::_Exit(exit_code); }
#endif

}  // namespace nanotune
