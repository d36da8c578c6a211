// nanotune: on-device self-supervised fine-tuning of PULP-Frontnet, from the command line.
#include <algorithm>
#include <exception>
#include <iostream>
#include <map>

#include "apps/nanotune/command.h"

namespace nanotune::apps {

std::vector<CommandInfo>& CommandRegistry() {
  static std::vector<CommandInfo> registry;
  return registry;
}

namespace {
std::string invocation;
}  // namespace

const std::string& InvocationCommandLine() { return invocation; }

}  // namespace nanotune::apps

int main(int argc, char** argv) {
  for (int i = 0; i < argc; ++i) {
    std::string arg = i == 0 ? "nanotune" : argv[i];
    if (arg.find_first_of(" \t'\"$") != std::string::npos) arg = "'" + arg + "'";
    nanotune::apps::invocation += (i ? " " : "") + arg;
  }
  using nanotune::apps::CommandRegistry;
  CLI::App app{"nanotune: on-device self-supervised fine-tuning of PULP-Frontnet for nano-drones"};
  app.require_subcommand(1);
  auto& registry = CommandRegistry();
  std::sort(registry.begin(), registry.end(),
            [](const auto& a, const auto& b) { return a.name < b.name; });
  std::map<CLI::App*, nanotune::apps::CommandRunner> runners;
  for (auto& command : registry) {
    CLI::App* sub = app.add_subcommand(command.name, command.description);
    runners[sub] = command.setup(*sub);
  }
  try {
    app.parse(argc, argv);
  } catch (const CLI::ParseError& e) {
    return app.exit(e);
  }
  for (auto& [sub, run] : runners) {
    if (sub->parsed()) {
      try {
        return run();
      } catch (const std::exception& e) {
        std::cerr << "nanotune " << sub->get_name() << ": error: " << e.what() << "\n";
        return 1;
      }
    }
  }
  return 1;
}
