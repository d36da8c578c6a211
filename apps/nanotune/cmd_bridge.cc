// `nanotune bridge aideck --host H --port P --lcm URL`: the AI-deck's WiFi camera
// stream (CPX) as image_t frames on LCM (docs/daemon.md).
#include <csignal>
#include <chrono>
#include <iostream>
#include <thread>

#include <lcm/lcm-cpp.hpp>

#include "apps/nanotune/cli_util.h"
#include "apps/nanotune/command.h"
#include "core/data/lcm_messages.h"
#include "services/aideck_bridge.h"
#include "services/daemon.h"
#include "services/message_intake.h"

namespace nanotune::apps {
namespace {

std::atomic<bool> g_stop{false};
void OnSignal(int) { g_stop = true; }

CommandRunner SetupAiDeck(CLI::App& app) {
  struct Options {
    std::string host = "192.168.4.1";
    int port = 5000;
    std::string url;
    std::string channel = "NANOTUNE_CAMERA";
  };
  auto opt = std::make_shared<Options>();
  app.description(
      "Read the AI-deck's WiFi image stream (Bitcraze CPX, raw or JPEG), turn each HM01B0 image into the 160x96 "
      "frame Frontnet takes (binned to 162 columns, centre 160x96), publish image_t. Reconnects when the stream "
      "ends; stops on SIGINT/SIGTERM.");
  app.add_option("--host", opt->host, "AI-deck address")->capture_default_str();
  app.add_option("--port", opt->port, "Streamer TCP port")->capture_default_str()->check(IntegerIn(1, 65535));
  app.add_option("--lcm", opt->url, "LCM URL to publish on")->required();
  return [opt]() {
    lcm::LCM lcm(opt->url);
    if (!lcm.good()) throw std::runtime_error("bridge: cannot open LCM at " + opt->url);
    std::signal(SIGINT, OnSignal);
    std::signal(SIGTERM, OnSignal);
    int64_t seq = 0;
    services::AiDeckBridge bridge(opt->host, opt->port, [&](const cv::Mat& frame) {
      nanotune_msgs::image_t message = data::FrameMessage(frame, services::WallClockUs(), seq++);
      lcm.publish(opt->channel, &message);
    });
    while (!g_stop) {
      try {
        const std::string ended = bridge.RunOnce(g_stop);
        std::cerr << "bridge: " << ended << " after " << bridge.frames() << " frames\n";
      } catch (const std::exception& e) {
        std::cerr << e.what() << "; retrying in 1 s\n";
      }
      for (int k = 0; k < 10 && !g_stop; ++k) std::this_thread::sleep_for(std::chrono::milliseconds(100));
    }
    for (const auto& [cause, count] : bridge.discarded()) std::cerr << "bridge: discarded " << count << " (" << cause << ")\n";
    return 0;
  };
}

CommandRunner SetupBridge(CLI::App& bridge) {
  static const std::vector<CommandInfo> kinds = {
      {"aideck", "Bitcraze AI-deck WiFi camera stream (CPX) -> image_t", SetupAiDeck}};
  return AddSubcommands(bridge, kinds);
}

NANOTUNE_REGISTER_COMMAND("bridge", "Bridges from real cameras to the daemon's LCM channels", SetupBridge);

}  // namespace
}  // namespace nanotune::apps
