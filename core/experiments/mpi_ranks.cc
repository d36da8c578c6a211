#include "core/experiments/mpi_ranks.h"

#include <cstdlib>
#include <cstring>
#include <deque>
#include <stdexcept>
#include <vector>

#if NANOTUNE_HAVE_MPI
#include <mpi.h>
#endif

namespace nanotune::experiments {
namespace {

#if NANOTUNE_HAVE_MPI
constexpr int kResultTag = 17;

class MpiRanks final : public Ranks {
 public:
  MpiRanks() {
    int initialized = 0;
    MPI_Initialized(&initialized);
    if (!initialized) MPI_Init(nullptr, nullptr);
    MPI_Comm_rank(MPI_COMM_WORLD, &rank_);
    MPI_Comm_size(MPI_COMM_WORLD, &size_);
  }
  ~MpiRanks() override {
    int finalized = 0;
    MPI_Finalized(&finalized);
    if (!finalized) MPI_Finalize();
  }

  int rank() const override { return rank_; }
  int size() const override { return size_; }

  void Broadcast(std::vector<int64_t>& values) override {
    int64_t count = static_cast<int64_t>(values.size());
    MPI_Bcast(&count, 1, MPI_INT64_T, 0, MPI_COMM_WORLD);
    values.resize(static_cast<size_t>(count));
    if (count > 0) MPI_Bcast(values.data(), static_cast<int>(count), MPI_INT64_T, 0, MPI_COMM_WORLD);
  }

  void SendToRoot(int64_t run, std::string text) override {
    // The message: the run's index (8 bytes), then its rows. Kept alive until Finish().
    std::string& message = outbox_.emplace_back(sizeof(run), '\0');
    std::memcpy(message.data(), &run, sizeof(run));
    message += text;
    MPI_Request request;
    MPI_Isend(message.data(), static_cast<int>(message.size()), MPI_BYTE, 0, kResultTag, MPI_COMM_WORLD, &request);
    requests_.push_back(request);
  }

  std::optional<std::pair<int64_t, std::string>> ReceiveResult(bool wait) override {
    MPI_Status status;
    if (wait) {
      MPI_Probe(MPI_ANY_SOURCE, kResultTag, MPI_COMM_WORLD, &status);
    } else {
      int arrived = 0;
      MPI_Iprobe(MPI_ANY_SOURCE, kResultTag, MPI_COMM_WORLD, &arrived, &status);
      if (!arrived) return std::nullopt;
    }
    int bytes = 0;
    MPI_Get_count(&status, MPI_BYTE, &bytes);
    std::string message(static_cast<size_t>(bytes), '\0');
    MPI_Recv(message.data(), bytes, MPI_BYTE, status.MPI_SOURCE, kResultTag, MPI_COMM_WORLD, MPI_STATUS_IGNORE);
    int64_t run = -1;
    if (message.size() < sizeof(run)) throw std::runtime_error("MPI: a result message shorter than its header");
    std::memcpy(&run, message.data(), sizeof(run));
    return std::make_pair(run, message.substr(sizeof(run)));
  }

  void Finish() override {
    if (!requests_.empty()) MPI_Waitall(static_cast<int>(requests_.size()), requests_.data(), MPI_STATUSES_IGNORE);
    requests_.clear();
    outbox_.clear();
    MPI_Barrier(MPI_COMM_WORLD);
  }

  [[noreturn]] void Abort(int exit_code) override {
    MPI_Abort(MPI_COMM_WORLD, exit_code);
    std::_Exit(exit_code);
  }

 private:
  int rank_ = 0;
  int size_ = 1;
  std::deque<std::string> outbox_;  // a deque: growing it never moves a buffer MPI holds
  std::vector<MPI_Request> requests_;
};
#endif

bool HasVariable(const char* name) {
  const char* value = std::getenv(name);
  return value != nullptr && *value != '\0';
}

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

std::unique_ptr<Ranks> StartMpiIfLaunched() {
  if (!LaunchedByMpi()) return nullptr;
#if NANOTUNE_HAVE_MPI
  return std::make_unique<MpiRanks>();
#else
  throw std::runtime_error(
      "this process was started by an MPI launcher, but this nanotune was built without MPI; install Open MPI "
      "(scripts/install_deps.sh) and rebuild, or run `nanotune experiment` without mpirun");
#endif
}

}  // namespace nanotune::experiments
