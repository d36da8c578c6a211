// `nanotune command`: sign and send one command to `nanotune daemon`, wait for its
// answer (daemon_answer_t on the answer channel). Only an answer under this command's
// nonce whose tag verifies under the key counts (with --insecure: an unsigned one);
// anything else on the channel is ignored, so another process on the bus cannot answer
// for the daemon. Exit 0 only when the daemon accepted the command and finished it
// ("done"); 1 when it rejected it or the job failed; 3 on timeout.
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
  std::optional<std::string> key;  // none: --insecure
  std::optional<nlohmann::json> final_answer;
  int64_t unverified = 0;
  void OnAnswer(const lcm::ReceiveBuffer* buffer, const std::string&) {
    services::RejectCause cause;
    auto answer = services::DecodeChecked<nanotune_msgs::daemon_answer_t>(buffer->data,
                                                                          static_cast<int>(buffer->data_size), &cause);
    if (!answer || answer->nonce != nonce || final_answer) return;
    if (!services::AnswerVerifies(*answer, key)) {
      if (unverified++ == 0) std::cerr << "command: ignoring an answer under this nonce that does not verify\n";
      return;
    }
    nlohmann::json payload = nlohmann::json::parse(answer->payload_json, nullptr, false);
    nlohmann::json out = {{"command", answer->command}, {"state", answer->state},
                          {"message", answer->message}, {"model_id", answer->model_id},
                          {"payload", payload.is_discarded() ? nlohmann::json(answer->payload_json) : payload}};
    std::cerr << "command: " << answer->state << ": " << answer->message << "\n";
    if (answer->state != "accepted") final_answer = out;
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
      "{duration_s, rate_hz, size, still_only}, finetune {method, labels, epochs, dt, precision, collection (a name "
      "in DIR/collections/), holdback, seed, lr, batch, swap}, swap, rollback, save {name: written under "
      "DIR/exports/}, or status. Only the daemon's signed answer to this command is taken. Prints the answer as JSON; "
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
    if (!opt->insecure) waiter.key = services::LoadCommandKey(opt->key_file);
    lcm.subscribe(channels.answer, &AnswerWaiter::OnAnswer, &waiter);
    command.utime = services::WallClockUs();
    if (waiter.key) services::SignCommand(command, *waiter.key);
    command.tag_size = static_cast<int32_t>(command.tag.size());
    lcm.publish(channels.command, &command);
    const auto deadline = std::chrono::steady_clock::now() + std::chrono::duration<double>(opt->timeout_s);
    while (!waiter.final_answer && std::chrono::steady_clock::now() < deadline) lcm.handleTimeout(100);
    if (!waiter.final_answer) {
      std::cerr << "command: no final answer to " << opt->command << " within " << opt->timeout_s
                << " s (the daemon does not answer a command it cannot verify: check the key, and that this "
                   "clock is within the daemon's command window of its own)\n";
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
