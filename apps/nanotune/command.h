#pragma once
// Subcommands of the `nanotune` executable. Each cmd_*.cc file registers its
// subcommands with NANOTUNE_REGISTER_COMMAND; main.cc builds the CLI11 app from
// the registry. A command's Setup adds its options to a CLI11 subcommand and
// returns the function that runs it (returning the process exit code).

#include <functional>
#include <string>
#include <vector>

#include <CLI/CLI.hpp>

namespace nanotune::apps {

using CommandRunner = std::function<int()>;
using CommandSetup = std::function<CommandRunner(CLI::App& subcommand)>;

struct CommandInfo {
  std::string name;         // e.g. "info", "bench"
  std::string description;  // one line for `nanotune --help`
  CommandSetup setup;
};

std::vector<CommandInfo>& CommandRegistry();
// The command line of this process, shell-quoted where needed (for records of a run).
const std::string& InvocationCommandLine();
// Benchmarks: `nanotune bench NAME ...`, each printing one JSON object.
std::vector<CommandInfo>& BenchRegistry();

// Adds `commands` as nested subcommands of `parent` (one of them required) and returns
// the runner that runs whichever was given: `nanotune bench train`, `flight info`.
CommandRunner AddSubcommands(CLI::App& parent, const std::vector<CommandInfo>& commands);

struct CommandRegistrar {
  CommandRegistrar(std::vector<CommandInfo>& registry, std::string name, std::string description,
                   CommandSetup setup) {
    registry.push_back({std::move(name), std::move(description), std::move(setup)});
  }
};

}  // namespace nanotune::apps

// Registrars are numbered by __COUNTER__, not __LINE__: the CLI compiles as one unit
// (NANOTUNE_UNITY_BUILD), where two files may register on the same line.
#define NANOTUNE_CONCAT_INNER(a, b) a##b
#define NANOTUNE_CONCAT(a, b) NANOTUNE_CONCAT_INNER(a, b)
#define NANOTUNE_REGISTER_COMMAND(name, description, setup)                                  \
  static ::nanotune::apps::CommandRegistrar NANOTUNE_CONCAT(nanotune_command_, __COUNTER__)( \
      ::nanotune::apps::CommandRegistry(), name, description, setup)
#define NANOTUNE_REGISTER_BENCH(name, description, setup)                                    \
  static ::nanotune::apps::CommandRegistrar NANOTUNE_CONCAT(nanotune_bench_, __COUNTER__)(   \
      ::nanotune::apps::BenchRegistry(), name, description, setup)
