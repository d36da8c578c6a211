# The `nanotune` command line: main.cc dispatches to the subcommands that the
# cmd_*.cc files register (see apps/nanotune/command.h).
file(GLOB NANOTUNE_CLI_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/nanotune/*.cc)
add_executable(nanotune ${NANOTUNE_CLI_SOURCES})
set_target_properties(nanotune PROPERTIES UNITY_BUILD ${NANOTUNE_UNITY_BUILD} UNITY_BUILD_BATCH_SIZE 0)
target_link_libraries(nanotune PRIVATE nanotune_flags nanotune::services nanotune::gapmodel nanotune::quant
  nanotune::experiments nanotune::sim nanotune::train nanotune::report nanotune::data nanotune::nn
  nanotune::geometry nanotune::util nanotune_lcm_types CLI11::CLI11 nlohmann_json::nlohmann_json)
# The executable finds its data (models, chips) in ../share/nanotune beside its own
# folder: <prefix>/share/nanotune when installed, <build>/share/nanotune in the build tree.
install(TARGETS nanotune RUNTIME DESTINATION ${CMAKE_INSTALL_BINDIR} COMPONENT runtime)
