// The AI-deck bridge against a fake CPX streamer on 127.0.0.1: raw and JPEG images,
// truncated and malformed packets.
#include <arpa/inet.h>
#include <netinet/in.h>
#include <sys/socket.h>
#include <unistd.h>

#include <poll.h>

#include <chrono>
#include <condition_variable>
#include <mutex>
#include <thread>

#include <gtest/gtest.h>
#include <opencv2/imgcodecs.hpp>
#include <opencv2/imgproc.hpp>

#include "services/aideck_bridge.h"
#include "services/cpx.h"

namespace nanotune::services {
namespace {

// An HM01B0-sized raw image constant over 2x2 blocks: binning gives (3R + 5C) % 256.
CpxImage RawImage() {
  CpxImage image{324, 244, 1, 0, {}};
  image.bytes.resize(324 * 244);
  for (int r = 0; r < 244; ++r)
    for (int c = 0; c < 324; ++c) image.bytes[r * 324 + c] = static_cast<uint8_t>((3 * (r / 2) + 5 * (c / 2)) % 256);
  return image;
}

void ExpectBinnedCentre(const cv::Mat& frame) {
  ASSERT_EQ(frame.cols, 160);
  ASSERT_EQ(frame.rows, 96);
  // 162x122 after binning; the centre 160x96 starts at column 1, row 13.
  for (int y = 0; y < 96; ++y)
    for (int x = 0; x < 160; ++x) ASSERT_EQ(frame.at<uint8_t>(y, x), (3 * (y + 13) + 5 * (x + 1)) % 256) << y << "," << x;
}

TEST(Cpx, ParserSplitsPacketsFedByteByByteAndNoticesALostSync) {
  const std::vector<uint8_t> stream = EncodeCpxImage(RawImage(), 1000);
  CpxStreamParser parser;
  CpxImageAssembler assembler;
  std::optional<CpxImage> image;
  int packets = 0;
  for (uint8_t byte : stream) {
    parser.Feed(&byte, 1);
    while (auto packet = parser.Next()) {
      ++packets;
      EXPECT_EQ(packet->target, 3);
      EXPECT_EQ(packet->source, 4);
      if (auto done = assembler.Feed(*packet)) image = done;
    }
  }
  EXPECT_EQ(packets, 1 + (324 * 244 + 999) / 1000);
  ASSERT_TRUE(image);
  std::string why;
  auto frame = FrontnetFrameFromCpx(*image, &why);
  ASSERT_TRUE(frame) << why;
  ExpectBinnedCentre(*frame);
  const uint8_t bad[4] = {1, 0, 0, 0};  // length 1: no room for the routing bytes
  parser.Feed(bad, 4);
  EXPECT_FALSE(parser.Next());
  EXPECT_TRUE(parser.broken());
}

TEST(Cpx, AssemblerDiscardsTruncatedOverrunAndBadImages) {
  CpxImageAssembler assembler;
  auto feed_stream = [&](const std::vector<uint8_t>& bytes) {
    CpxStreamParser parser;
    parser.Feed(bytes.data(), bytes.size());
    int images = 0;
    while (auto packet = parser.Next()) images += assembler.Feed(*packet).has_value();
    return images;
  };
  std::vector<uint8_t> truncated = EncodeCpxImage(RawImage(), 1000);
  truncated.resize(truncated.size() / 2);
  // Cut at a packet boundary: re-parse the half and keep whole packets only.
  EXPECT_EQ(feed_stream(truncated), 0);
  EXPECT_EQ(feed_stream(EncodeCpxImage(RawImage(), 1000)), 1);
  EXPECT_EQ(assembler.discarded().at("truncated_image"), 1);
  CpxImage huge{4000, 10, 1, 0, std::vector<uint8_t>(16, 0)};
  EXPECT_EQ(feed_stream(EncodeCpxImage(huge)), 0);
  EXPECT_EQ(assembler.discarded().at("bad_header"), 1);
  EXPECT_GE(assembler.discarded().at("data_without_header"), 1);
  std::string why;
  CpxImage short_raw{324, 244, 1, 0, std::vector<uint8_t>(100, 0)};
  EXPECT_FALSE(FrontnetFrameFromCpx(short_raw, &why));
  CpxImage not_jpeg{324, 244, 1, 1, std::vector<uint8_t>(100, 7)};
  EXPECT_FALSE(FrontnetFrameFromCpx(not_jpeg, &why));
  EXPECT_EQ(why, "undecodable JPEG");
}

// A 100x100 JPEG, and the same bytes with the SOF0 frame size patched to `side` x
// `side`: 354 bytes of this claim 16000x16000, which a decoder allocates (about 300 MB
// and 1 s each) and fills with garbage.
std::vector<uint8_t> SmallJpeg() {
  cv::Mat picture(100, 100, CV_8UC1, cv::Scalar(90));
  std::vector<uint8_t> jpeg;
  cv::imencode(".jpg", picture, jpeg);
  return jpeg;
}
std::vector<uint8_t> JpegClaiming(int side) {
  std::vector<uint8_t> jpeg = SmallJpeg();
  for (size_t i = 2; i + 8 < jpeg.size(); ++i) {
    if (jpeg[i] == 0xFF && jpeg[i + 1] == 0xC0) {  // SOF0: length, precision, height, width
      for (size_t at : {i + 5, i + 7}) {
        jpeg[at] = static_cast<uint8_t>(side >> 8);
        jpeg[at + 1] = static_cast<uint8_t>(side & 255);
      }
      return jpeg;
    }
  }
  ADD_FAILURE() << "OpenCV's JPEG has no SOF0";
  return jpeg;
}

TEST(Cpx, AJpegIsSizedFromItsHeaderAndOneThatDisagreesWithCpxIsNotDecoded) {
  EXPECT_EQ(JpegFrameSize(SmallJpeg()), cv::Size(100, 100));
  EXPECT_EQ(JpegFrameSize(JpegClaiming(16000)), cv::Size(16000, 16000));
  EXPECT_EQ(JpegFrameSize(std::vector<uint8_t>(100, 7)), std::nullopt);
  std::vector<uint8_t> cut = SmallJpeg();
  cut.resize(20);  // before the SOF
  EXPECT_EQ(JpegFrameSize(cut), std::nullopt);

  std::string why;
  EXPECT_FALSE(FrontnetFrameFromCpx({100, 100, 1, 1, JpegClaiming(16000)}, &why));
  EXPECT_NE(why.find("16000x16000 in a 100x100 header"), std::string::npos) << why;
  // The honest 100x100 JPEG is still a frame (scaled up to 162 columns, centre cut).
  EXPECT_TRUE(FrontnetFrameFromCpx({100, 100, 1, 1, SmallJpeg()}, &why)) << why;
}

// Serves `stream` to the first client on a free 127.0.0.1 port, then closes; or, when
// `hold_open`, keeps the connection open and silent until the client hangs up (at most
// 30 s), which `client_hung_up` then says.
class FakeStreamer {
 public:
  explicit FakeStreamer(std::vector<uint8_t> stream, bool hold_open = false) {
    listen_fd_ = socket(AF_INET, SOCK_STREAM, 0);
    sockaddr_in address{};
    address.sin_family = AF_INET;
    address.sin_addr.s_addr = htonl(INADDR_LOOPBACK);
    bind(listen_fd_, reinterpret_cast<sockaddr*>(&address), sizeof address);
    socklen_t length = sizeof address;
    getsockname(listen_fd_, reinterpret_cast<sockaddr*>(&address), &length);
    port_ = ntohs(address.sin_port);
    listen(listen_fd_, 1);
    thread_ = std::thread([this, hold_open, stream = std::move(stream)] {
      const int fd = accept(listen_fd_, nullptr, nullptr);
      for (size_t sent = 0; fd >= 0 && sent < stream.size();) {
        const ssize_t n = send(fd, stream.data() + sent, std::min<size_t>(1500, stream.size() - sent), MSG_NOSIGNAL);
        if (n <= 0) break;
        sent += static_cast<size_t>(n);
      }
      if (fd >= 0 && hold_open) {
        pollfd p{fd, POLLIN, 0};
        uint8_t byte;
        if (poll(&p, 1, 30000) == 1 && recv(fd, &byte, 1, 0) == 0) client_hung_up_ = true;
      }
      if (fd >= 0) close(fd);
    });
  }
  bool client_hung_up() const { return client_hung_up_; }
  ~FakeStreamer() {
    thread_.join();
    close(listen_fd_);
  }
  int port() const { return port_; }

 private:
  int listen_fd_ = -1;
  int port_ = 0;
  std::atomic<bool> client_hung_up_{false};
  std::thread thread_;
};

// RunOnce with `stop` set after 60 s whatever happens: a bridge that never returns then
// fails the test's expectations instead of hanging the suite.
std::string RunOnceGuarded(AiDeckBridge& bridge) {
  std::atomic<bool> stop{false};
  std::mutex mutex;
  std::condition_variable done;
  bool finished = false;
  std::thread watchdog([&] {
    std::unique_lock<std::mutex> lock(mutex);
    if (!done.wait_for(lock, std::chrono::seconds(60), [&] { return finished; })) stop = true;
  });
  std::string ended;
  try {
    ended = bridge.RunOnce(stop);
  } catch (...) {
    ended = "threw";
  }
  {
    std::lock_guard<std::mutex> lock(mutex);
    finished = true;
  }
  done.notify_one();
  watchdog.join();
  return ended;
}

void Append(std::vector<uint8_t>& a, const std::vector<uint8_t>& b) { a.insert(a.end(), b.begin(), b.end()); }

TEST(AiDeckBridge, FakeStreamerWithRawJpegTruncatedAndMalformedPackets) {
  std::vector<uint8_t> stream = EncodeCpxImage(RawImage(), 1020);
  std::vector<uint8_t> partial = EncodeCpxImage(RawImage(), 1020);
  partial.resize(11 * 1024 + 15);  // header and ten whole data packets
  Append(stream, partial);         // a truncated image: its next header discards it
  cv::Mat picture(244, 324, CV_8UC1);
  cv::randu(picture, 0, 255);
  cv::GaussianBlur(picture, picture, cv::Size(9, 9), 3);
  std::vector<uint8_t> jpeg;
  cv::imencode(".jpg", picture, jpeg, {cv::IMWRITE_JPEG_QUALITY, 95});
  Append(stream, EncodeCpxImage({324, 244, 1, 1, jpeg}, 1020));
  const uint8_t desync[6] = {1, 0, 0x1b, 5, 0, 0};  // length 1
  stream.insert(stream.end(), desync, desync + sizeof desync);
  Append(stream, EncodeCpxImage(RawImage(), 1020));  // never read: the stream is broken before it

  FakeStreamer streamer(stream);
  std::vector<cv::Mat> frames;
  AiDeckBridge bridge("127.0.0.1", streamer.port(), [&](const cv::Mat& f) { frames.push_back(f.clone()); });
  std::atomic<bool> stop{false};
  const std::string ended = bridge.RunOnce(stop);
  EXPECT_NE(ended.find("out of sync"), std::string::npos) << ended;
  ASSERT_EQ(frames.size(), 2u);
  ExpectBinnedCentre(frames[0]);
  // The JPEG frame: the same binning and crop of what OpenCV decodes.
  const cv::Mat decoded = cv::imdecode(jpeg, cv::IMREAD_GRAYSCALE);
  cv::Mat binned;
  cv::resize(decoded, binned, cv::Size(162, 122), 0, 0, cv::INTER_AREA);
  EXPECT_EQ(cv::norm(frames[1], binned(cv::Rect(1, 13, 160, 96)), cv::NORM_INF), 0.0);
  EXPECT_EQ(bridge.discarded().at("truncated_image"), 1);
}

TEST(AiDeckBridge, AStreamerThatHangsUpMidPacketEndsTheConnection) {
  std::vector<uint8_t> stream = EncodeCpxImage(RawImage(), 1020);
  std::vector<uint8_t> cut = EncodeCpxImage(RawImage(), 1020);
  cut.resize(5000);  // ends inside a packet
  Append(stream, cut);
  FakeStreamer streamer(stream);
  int frames = 0;
  AiDeckBridge bridge("127.0.0.1", streamer.port(), [&](const cv::Mat&) { ++frames; });
  std::atomic<bool> stop{false};
  EXPECT_EQ(bridge.RunOnce(stop), "closed by the streamer");
  EXPECT_EQ(frames, 1);
  EXPECT_THROW(AiDeckBridge("127.0.0.1", 1, [](const cv::Mat&) {}).RunOnce(stop), std::runtime_error);
}

// Images whose JPEG SOF disagrees with the CPX header are dropped undecoded; the honest
// image after them is the one frame published.
TEST(AiDeckBridge, JpegBombsAreDroppedAndTheFrameAfterThemIsPublished) {
  std::vector<uint8_t> stream;
  constexpr int kBombs = 20;
  for (int k = 0; k < kBombs; ++k) Append(stream, EncodeCpxImage({100, 100, 1, 1, JpegClaiming(16000)}));
  Append(stream, EncodeCpxImage(RawImage(), 1020));
  FakeStreamer streamer(stream);
  std::vector<cv::Mat> frames;
  AiDeckBridge bridge("127.0.0.1", streamer.port(), [&](const cv::Mat& f) { frames.push_back(f.clone()); });
  EXPECT_EQ(RunOnceGuarded(bridge), "closed by the streamer");
  ASSERT_EQ(frames.size(), 1u);
  ExpectBinnedCentre(frames[0]);
  const auto discarded = bridge.discarded();
  const auto count = [&](const std::string& cause) { return discarded.count(cause) ? discarded.at(cause) : 0; };
  // Each bomb is either refused by its size or dropped from a full queue, never decoded.
  EXPECT_EQ(count("JPEG size differs from its CPX header") + count("decoder_busy"), kBombs);
  EXPECT_GE(count("JPEG size differs from its CPX header"), 1);
}

// A streamer that goes silent with its socket open: the bridge hangs up after the read
// timeout (its caller then reconnects) instead of waiting forever. While the frame
// callback is held, at most max_queued_images images wait; the rest are dropped.
TEST(AiDeckBridge, ASilentStreamerIsHungUpOnAndAFloodQueuesBoundedWork) {
  constexpr int kImages = 10, kQueue = 4;
  std::vector<uint8_t> stream;
  for (int k = 0; k < kImages; ++k) Append(stream, EncodeCpxImage(RawImage(), 1020));
  FakeStreamer streamer(stream, /*hold_open=*/true);
  int frames = 0;
  AiDeckBridge bridge(
      "127.0.0.1", streamer.port(),
      [&](const cv::Mat&) {
        // The first frame waits until the bridge has hung up, so every image has been
        // read (and queued or dropped) while the decoder was busy with it.
        for (int k = 0; k < 600 && frames == 0 && !streamer.client_hung_up(); ++k) {
          std::this_thread::sleep_for(std::chrono::milliseconds(50));
        }
        ++frames;
      },
      AiDeckBridgeOptions{.read_timeout = std::chrono::milliseconds(300), .max_queued_images = kQueue});
  const std::string ended = RunOnceGuarded(bridge);
  EXPECT_NE(ended.find("went silent"), std::string::npos) << ended;
  EXPECT_TRUE(streamer.client_hung_up());
  // At most the one held and the newest kQueue were converted; every other was dropped.
  const int64_t dropped = bridge.discarded()["decoder_busy"];
  EXPECT_LE(frames, 1 + kQueue);
  EXPECT_EQ(frames + dropped, kImages);
}

}  // namespace
}  // namespace nanotune::services
