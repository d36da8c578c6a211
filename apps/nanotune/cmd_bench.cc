// `nanotune bench NAME`: the benchmarks registered with NANOTUNE_REGISTER_BENCH.
#include <map>
#include <memory>

#include "apps/nanotune/command.h"

namespace nanotune::apps {

std::vector<CommandInfo>& BenchRegistry() {
  static std::vector<CommandInfo> registry;
  return registry;
}

namespace {

CommandRunner SetupBench(CLI::App& bench) {
  bench.require_subcommand(1);
  auto runners = std::make_shared<std::map<CLI::App*, CommandRunner>>();
  for (auto& info : BenchRegistry()) {
    CLI::App* sub = bench.add_subcommand(info.name, info.description);
    (*runners)[sub] = info.setup(*sub);
  }
  return [runners]() {
    for (auto& [sub, run] : *runners) {
      if (sub->parsed()) return run();
    }
    return 1;
  };
}

NANOTUNE_REGISTER_COMMAND("bench", "Benchmarks (print one JSON object each)", SetupBench);

}  // namespace
}  // namespace nanotune::apps
