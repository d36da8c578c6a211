# The `nanotune` command line: main.cc dispatches to the subcommands that the
# cmd_*.cc files register (see apps/nanotune/command.h).
file(GLOB NANOTUNE_CLI_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/nanotune/*.cc)
add_executable(nanotune ${NANOTUNE_CLI_SOURCES})
target_link_libraries(nanotune PRIVATE nanotune_services nanotune_gapmodel nanotune_quant nanotune_core
  CLI11::CLI11 nlohmann_json::nlohmann_json)
