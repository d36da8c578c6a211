#include "apps/nanotune/command.h"

#include <map>
#include <memory>

namespace nanotune::apps {

CommandRunner AddSubcommands(CLI::App& parent, const std::vector<CommandInfo>& commands) {
  parent.require_subcommand(1);
  auto runners = std::make_shared<std::map<CLI::App*, CommandRunner>>();
  for (const CommandInfo& info : commands) {
    CLI::App* sub = parent.add_subcommand(info.name, info.description);
    (*runners)[sub] = info.setup(*sub);
  }
  return [runners]() {
    for (auto& [sub, run] : *runners) {
      if (sub->parsed()) return run();
    }
    return 1;
  };
}

}  // namespace nanotune::apps
