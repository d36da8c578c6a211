// `nanotune command`: sign and send one command to `nanotune daemon`, wait for its
// answer on the status channel. Exit 0 only when the daemon accepted the command and
// finished it ("done"); 1 when it rejected it or the job failed; 3 on timeout.
#include <chrono>
#include <iostream>

#include <lcm/lcm-cpp.hpp>
#include <nlohmann/json.hpp>

#include "apps/nanotune/cli_util.h"
#include "apps/nanotune/command.h"
#include "services/command_auth.h"
#include "services/daemon.h"

namespace nanotune::apps {
namespace {

struct AnswerWaiter {
  std::string nonce;
  std::optional<nlohmann::json> final_answer;
  void OnStatus(const lcm::ReceiveBuffer* buffer, const std::string&) {
    services::RejectCause cause;
    auto status = services::DecodeChecked<nanotune_msgs::daemon_status_t>(buffer->data,
                                                                          static_cast<int>(buffer->data_size), &cause);
    if (!status || status->answer_nonce != nonce) return;
    nlohmann::json payload = nlohmann::json::parse(status->payload_json, nullptr, false);
    nlohmann::json answer = {{"command", status->answer_command}, {"state", status->answer_state},
                             {"message", status->answer_message}, {"model_id", status->model_id},
                             {"payload", payload.is_discarded() ? nlohmann::json(status->payload_json) : payload}};
    std::cerr << "command: " << status->answer_state << ": " << status->answer_message << "\n";
    if (status->answer_state != "accepted") final_answer = answer;
  }
};

CommandRunner SetupCommand(CLI::App& app) {
  struct Options {
    std::string url, key_file, command, args = "{}";
    bool insecure = false;
    double timeout_s = 10.0;
  };
  auto opt = std::make_shared<Options>();
  app.description(
      "Sign (HMAC-SHA256), send one command to `nanotune daemon` and wait for its answer. COMMAND is collect "
      "{duration_s, rate_hz, size, still_only}, finetune {method, labels, epochs, dt, precision, collection, "
      "holdback, seed, lr, batch, swap}, swap, rollback, save {path}, or status. Prints the answer as JSON; "
      "exits 0 only when it was accepted and done, 1 when rejected or failed, 3 on timeout.");
  app.add_option("--lcm", opt->url, "LCM URL of the daemon's bus")->required();
  auto* key = app.add_option("--key-file", opt->key_file, "The daemon's HMAC key (mode 600)")->check(CLI::ExistingFile);
  auto* insecure = app.add_flag("--insecure", opt->insecure, "Send unsigned (the daemon must run --insecure-commands)");
  key->excludes(insecure);
  app.add_option("COMMAND", opt->command, "collect, finetune, swap, rollback, save, status")
      ->required()->check(CLI::IsMember({"collect", "finetune", "swap", "rollback", "save", "status"}));
  app.add_option("--args", opt->args, "Arguments as a JSON object")->capture_default_str();
  app.add_option("--timeout", opt->timeout_s, "Seconds to wait for the answer")->capture_default_str()
      ->check(PositiveAtMost(86400));
  return [opt]() {
    if (opt->key_file.empty() && !opt->insecure) throw std::invalid_argument("command: pass --key-file FILE or --insecure");
    const nlohmann::json args = nlohmann::json::parse(opt->args, nullptr, false);
    if (args.is_discarded() || !args.is_object()) {
      throw std::invalid_argument("command: --args " + opt->args + " is not a JSON object (e.g. '{\"epochs\": 5}')");
    }
    lcm::LCM lcm(opt->url);
    if (!lcm.good()) throw std::runtime_error("command: cannot open LCM at " + opt->url);
    AnswerWaiter waiter;
    nanotune_msgs::daemon_command_t command{};
    command.nonce = services::RandomNonce();
    command.command = opt->command;
    command.args_json = args.dump();
    waiter.nonce = command.nonce;
    const services::DaemonChannels channels;
    lcm.subscribe(channels.status, &AnswerWaiter::OnStatus, &waiter);
    command.utime = services::WallClockUs();
    if (!opt->insecure) services::SignCommand(command, services::LoadCommandKey(opt->key_file));
    command.tag_size = static_cast<int32_t>(command.tag.size());
    lcm.publish(channels.command, &command);
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(opt->timeout_s);
    while (!waiter.final_answer && std::chrono::steady_clock::now() < deadline) lcm.handleTimeout(100);
    if (!waiter.final_answer) {
      std::cerr << "command: no final answer to " << opt->command << " within " << opt->timeout_s << " s\n";
      return 3;
    }
    std::cout << waiter.final_answer->dump(2) << std::endl;
    return (*waiter.final_answer)["state"] == "done" ? 0 : 1;
  };
}

NANOTUNE_REGISTER_COMMAND("command", "Send one signed command to `nanotune daemon` and wait for its answer",
                          SetupCommand);

}  // namespace
}  // namespace nanotune::apps
