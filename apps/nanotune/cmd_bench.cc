// `nanotune bench NAME`: the benchmarks registered with NANOTUNE_REGISTER_BENCH.
#include "apps/nanotune/command.h"

namespace nanotune::apps {

std::vector<CommandInfo>& BenchRegistry() {
  static std::vector<CommandInfo> registry;
  return registry;
}

namespace {

CommandRunner SetupBench(CLI::App& bench) { return AddSubcommands(bench, BenchRegistry()); }

NANOTUNE_REGISTER_COMMAND("bench", "Benchmarks (print one JSON object each)", SetupBench);

}  // namespace
}  // namespace nanotune::apps
