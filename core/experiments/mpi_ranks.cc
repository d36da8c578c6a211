#include "core/experiments/mpi_ranks.h"

#include <cstring>
#include <stdexcept>
#include <utility>

namespace nanotune::experiments {
namespace {

constexpr int kResultTag = 17;

class MpiRanks final : public Ranks {
 public:
  explicit MpiRanks(std::shared_ptr<MpiWorld> world) : world_(std::move(world)) {}

  int rank() const override { return world_->rank(); }
  int size() const override { return world_->size(); }

  void Broadcast(std::vector<int64_t>& values) override { world_->Broadcast(values); }

  void SendToRoot(int64_t run, std::string text) override {
    // The message: the run's index (8 bytes), then its rows.
    std::string message(sizeof(run), '\0');
    std::memcpy(message.data(), &run, sizeof(run));
    message += text;
    world_->SendWithoutWaiting(0, kResultTag, std::move(message));
  }

  std::optional<std::pair<int64_t, std::string>> ReceiveResult(bool wait) override {
    std::optional<std::pair<int, std::string>> received = world_->ReceiveAny(kResultTag, wait);
    if (!received) return std::nullopt;
    const std::string& message = received->second;
    int64_t run = -1;
    if (message.size() < sizeof(run)) throw std::runtime_error("MPI: a result message shorter than its header");
    std::memcpy(&run, message.data(), sizeof(run));
    return std::make_pair(run, message.substr(sizeof(run)));
  }

  void Finish() override { world_->Finish(); }

  [[noreturn]] void Abort(int exit_code) override { world_->Abort(exit_code); }

 private:
  std::shared_ptr<MpiWorld> world_;
};

}  // namespace

std::unique_ptr<Ranks> StartMpiIfLaunched() {
  std::shared_ptr<MpiWorld> world = MpiWorld::OpenIfLaunched();
  if (world == nullptr) return nullptr;
  return std::make_unique<MpiRanks>(std::move(world));
}

}  // namespace nanotune::experiments
