// `nanotune daemon`: the LCM service on the ground laptop (docs/daemon.md).
#include <signal.h>
#include <unistd.h>

#include <csignal>
#include <iostream>

#include <lcm/lcm-cpp.hpp>

#include "apps/nanotune/cli_util.h"
#include "apps/nanotune/command.h"
#include "services/daemon.h"

namespace nanotune::apps {
namespace {

CommandRunner SetupDaemon(CLI::App& app) {
  auto opt = std::make_shared<services::DaemonOptions>();
  auto url = std::make_shared<std::string>();
  app.description(
      "Serve poses over LCM: a pose for every camera frame, status at >= 1 Hz, and authenticated commands "
      "(collect, finetune, swap, rollback, save, status; see `nanotune command`). Settings beyond these flags "
      "(health threshold, automatic collection, queue size, command window) are read from DIR/daemon.json; "
      "see docs/daemon.md.");
  app.add_option("--model", opt->model_path, "ONNX model to start from when the state dir holds no good model")
      ->required()->check(CLI::ExistingFile);
  app.add_option("--lcm", *url, "LCM URL, e.g. udpm://239.255.76.67:7667?ttl=0 or tcpq://127.0.0.1:7700")->required();
  app.add_option("--state-dir", opt->state_dir, "State directory: models, collected logs, journal (created if missing)")
      ->required();
  auto* key = app.add_option("--key-file", opt->key_file, "Shared HMAC-SHA256 key for commands (mode 600)")
                  ->check(CLI::ExistingFile);
  auto* insecure = app.add_flag("--insecure-commands", opt->insecure_commands,
                                "Accept unsigned commands from anyone on the LCM network (logged, shown in status)");
  key->excludes(insecure);
  auto allow_remote = std::make_shared<bool>(false);
  app.add_flag("--insecure-beyond-this-host", *allow_remote,
               "With --insecure-commands: accept an LCM URL that reaches other hosts (udpm ttl > 0, tcpq to a "
               "non-loopback address); refused otherwise")
      ->needs(insecure);
  AddThreadsOption(app, opt->threads, /*allow_default=*/true)
      ->description("Fine-tuning threads; 0: the cores inference does not use, at least 1 (inference has its own)");
  app.add_option("--camera-channel", opt->channels.camera, "image_t in")->capture_default_str();
  app.add_option("--odometry-channel", opt->channels.odometry, "odometry_t in")->capture_default_str();
  app.add_option("--pose-channel", opt->channels.pose, "pose_estimate_t out")->capture_default_str();
  app.add_option("--status-channel", opt->channels.status, "daemon_status_t out")->capture_default_str();
  app.add_option("--command-channel", opt->channels.command, "daemon_command_t in")->capture_default_str();
  return [opt, url, allow_remote]() {
    if (opt->key_file.empty() && !opt->insecure_commands) {
      throw std::invalid_argument("daemon: pass --key-file FILE (mode 600) or --insecure-commands");
    }
    if (opt->insecure_commands && !*allow_remote && services::LcmUrlReachesBeyondHost(*url)) {
      throw std::invalid_argument("daemon: --insecure-commands with --lcm " + *url +
                                  ", which reaches beyond this host: anyone there could command the daemon. Use "
                                  "--key-file, a loopback URL (udpm ttl=0, tcpq://127.0.0.1), or add "
                                  "--insecure-beyond-this-host");
    }
    services::ReadDaemonSettings(opt->state_dir + "/daemon.json", opt.get());
    // Block the stop signals before any thread starts, so that only sigwait sees them.
    sigset_t stop_signals;
    sigemptyset(&stop_signals);
    sigaddset(&stop_signals, SIGINT);
    sigaddset(&stop_signals, SIGTERM);
    pthread_sigmask(SIG_BLOCK, &stop_signals, nullptr);
    lcm::LCM lcm(*url);
    if (!lcm.good()) throw std::runtime_error("daemon: cannot open LCM at " + *url);
    // A lost bus wakes the sigwait below like a stop signal.
    opt->on_bus_lost = [] { kill(getpid(), SIGTERM); };
    services::Daemon daemon(*opt, &lcm);
    daemon.Start();
    std::cerr << "daemon: serving on " << *url << " with model " << daemon.live_model_id() << " (state in "
              << opt->state_dir << ")\n";
    int signal = 0;
    sigwait(&stop_signals, &signal);
    daemon.Stop();
    if (daemon.bus_lost()) {
      std::cerr << "daemon: stopped: the LCM bus is gone; exit " << services::kExitBusLost
                << " (a service manager restarts it)\n";
      return services::kExitBusLost;
    }
    std::cerr << "daemon: signal " << signal << ", stopped\n";
    return 0;
  };
}

NANOTUNE_REGISTER_COMMAND("daemon", "LCM service: poses for live frames, fine-tuning on command", SetupDaemon);

}  // namespace
}  // namespace nanotune::apps
