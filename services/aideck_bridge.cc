#include "services/aideck_bridge.h"

#include <fcntl.h>
#include <netdb.h>
#include <netinet/in.h>
#include <netinet/tcp.h>
#include <poll.h>
#include <sys/socket.h>
#include <unistd.h>

#include <cerrno>
#include <condition_variable>
#include <cstring>
#include <deque>
#include <exception>
#include <functional>
#include <iostream>
#include <mutex>
#include <stdexcept>
#include <thread>

namespace nanotune::services {
namespace {

using Clock = std::chrono::steady_clock;

// Keepalive probes after 2 s idle, every 1 s, 3 unanswered: a peer that is gone
// (powered off, out of WiFi range) ends the connection in about 5 s.
void EnableKeepalive(int fd) {
  const int on = 1, idle_s = 2, interval_s = 1, probes = 3;
  setsockopt(fd, SOL_SOCKET, SO_KEEPALIVE, &on, sizeof on);
  setsockopt(fd, IPPROTO_TCP, TCP_KEEPIDLE, &idle_s, sizeof idle_s);
  setsockopt(fd, IPPROTO_TCP, TCP_KEEPINTVL, &interval_s, sizeof interval_s);
  setsockopt(fd, IPPROTO_TCP, TCP_KEEPCNT, &probes, sizeof probes);
}

// A non-blocking connect bounded by `timeout` (and `stop`, checked every 100 ms); the
// socket stays non-blocking. Returns the connected socket or -1.
int ConnectWithin(const addrinfo& a, std::chrono::milliseconds timeout, const std::atomic<bool>& stop) {
  const int fd = socket(a.ai_family, a.ai_socktype | SOCK_NONBLOCK | SOCK_CLOEXEC, a.ai_protocol);
  if (fd < 0) return -1;
  if (connect(fd, a.ai_addr, a.ai_addrlen) == 0) return fd;
  if (errno != EINPROGRESS) {
    close(fd);
    return -1;
  }
  const Clock::time_point deadline = Clock::now() + timeout;
  while (!stop && Clock::now() < deadline) {
    pollfd p{fd, POLLOUT, 0};
    const int ready = poll(&p, 1, 100);
    if (ready < 0 && errno != EINTR) break;
    if (ready <= 0) continue;
    int error = 0;
    socklen_t length = sizeof error;
    if (getsockopt(fd, SOL_SOCKET, SO_ERROR, &error, &length) == 0 && error == 0) return fd;
    break;
  }
  close(fd);
  return -1;
}

// Reads CPX from `fd` until `stop`, the end of the stream, a broken stream or
// `read_timeout` of silence; hands each complete image to `enqueue`. Says which ended it.
std::string ReadImages(int fd, const std::atomic<bool>& stop, std::chrono::milliseconds read_timeout,
                       CpxImageAssembler& assembler, const std::function<void(CpxImage&&)>& enqueue) {
  CpxStreamParser parser;
  uint8_t buffer[16384];
  Clock::time_point last_data = Clock::now();
  while (!stop) {
    pollfd p{fd, POLLIN, 0};
    const int ready = poll(&p, 1, 100);
    if (ready < 0 && errno != EINTR) return "poll failed";
    if (ready <= 0) {
      if (Clock::now() - last_data >= read_timeout) {
        return "no data for " + std::to_string(read_timeout.count()) +
               " ms with the connection open (the streamer went silent)";
      }
      continue;
    }
    const ssize_t n = recv(fd, buffer, sizeof buffer, 0);
    if (n < 0 && (errno == EAGAIN || errno == EWOULDBLOCK || errno == EINTR)) continue;
    if (n == 0) return "closed by the streamer";
    if (n < 0) return std::string("read failed: ") + std::strerror(errno);
    last_data = Clock::now();
    parser.Feed(buffer, static_cast<size_t>(n));
    while (auto packet = parser.Next()) {
      if (auto image = assembler.Feed(*packet)) enqueue(std::move(*image));
    }
    if (parser.broken()) return "CPX stream out of sync (packet length below 2)";
  }
  return "stopped";
}

// Short cause names for the counts: the part of `why` before ": ".
std::string CauseOf(const std::string& why) { return why.substr(0, why.find(": ")); }

}  // namespace

std::map<std::string, int64_t> AiDeckBridge::discarded() const {
  std::map<std::string, int64_t> all = assembly_discards_;
  for (const auto& [cause, n] : conversion_discards_) all[cause] += n;
  return all;
}

int AiDeckBridge::Connect(const std::atomic<bool>& stop) const {
  addrinfo hints{};
  hints.ai_family = AF_UNSPEC;
  hints.ai_socktype = SOCK_STREAM;
  addrinfo* found = nullptr;
  const std::string where = host_ + ":" + std::to_string(port_);
  if (getaddrinfo(host_.c_str(), std::to_string(port_).c_str(), &hints, &found) != 0 || found == nullptr) {
    throw std::runtime_error("bridge: cannot resolve " + where);
  }
  int fd = -1;
  for (addrinfo* a = found; a != nullptr && fd < 0; a = a->ai_next) fd = ConnectWithin(*a, options_.read_timeout, stop);
  freeaddrinfo(found);
  if (fd < 0) throw std::runtime_error("bridge: cannot connect to the AI-deck streamer at " + where);
  EnableKeepalive(fd);
  return fd;
}

std::string AiDeckBridge::RunOnce(const std::atomic<bool>& stop) {
  const int fd = Connect(stop);

  // The decoder thread and its bounded queue: reading never waits for a decode, and a
  // flood of images costs at most max_queued_images conversions.
  std::mutex mutex;
  std::condition_variable wake;
  std::deque<CpxImage> queue;
  bool reading_done = false;
  int64_t dropped_busy = 0;
  std::exception_ptr callback_error;
  std::thread decoder([&] {
    for (;;) {
      std::unique_lock<std::mutex> lock(mutex);
      wake.wait(lock, [&] { return reading_done || !queue.empty(); });
      if (queue.empty()) return;
      const CpxImage image = std::move(queue.front());
      queue.pop_front();
      lock.unlock();
      std::string why;
      if (auto frame = FrontnetFrameFromCpx(image, &why)) {
        ++frames_;
        try {
          on_frame_(*frame);
        } catch (...) {
          lock.lock();
          if (!callback_error) callback_error = std::current_exception();
        }
      } else {
        // Only this thread touches conversion_discards_ until the join below.
        if (conversion_discards_[CauseOf(why)]++ == 0) std::cerr << "bridge: image discarded: " << why << "\n";
      }
    }
  });

  CpxImageAssembler assembler;
  std::string ended;
  std::exception_ptr read_error;  // the decoder is joined whatever happens
  try {
    ended = ReadImages(fd, stop, options_.read_timeout, assembler, [&](CpxImage&& image) {
      std::lock_guard<std::mutex> lock(mutex);
      if (static_cast<int>(queue.size()) >= options_.max_queued_images) {
        queue.pop_front();
        ++dropped_busy;
      }
      queue.push_back(std::move(image));
      wake.notify_one();
    });
  } catch (...) {
    read_error = std::current_exception();
  }
  close(fd);
  {
    std::lock_guard<std::mutex> lock(mutex);
    reading_done = true;
  }
  wake.notify_one();
  decoder.join();
  for (const auto& [cause, count] : assembler.discarded()) assembly_discards_[cause] += count;
  if (dropped_busy > 0) assembly_discards_["decoder_busy"] += dropped_busy;
  if (read_error) std::rethrow_exception(read_error);
  if (callback_error) std::rethrow_exception(callback_error);
  return ended;
}

}  // namespace nanotune::services
