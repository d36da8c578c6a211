# gapmodel: the cost model of GAP8/GAP9. It reads a model description (core/nn) only,
# so it brings in neither Ceres, OpenCV nor LCM.
nanotune_add_module(NAME gapmodel
  SOURCES chip.cc memory_plan.cc paper_table2.cc planner.cc run_inputs.cc step_cost.cc
          time_model.cc units.cc
  PUBLIC_DEPS nanotune::nn nlohmann_json::nlohmann_json
  PRIVATE_DEPS nanotune::report)

# The built-in chip descriptions are the JSON files in chips/, embedded at build time so
# that `--soc gap8|gap9` works wherever the binary runs; they are installed too, as
# starting points for `--soc-file`. Editing a file re-runs the configure step.
set(NANOTUNE_BUILTIN_CHIPS "")
file(GLOB NANOTUNE_CHIP_FILES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/chips/*.json)
foreach(chip_file ${NANOTUNE_CHIP_FILES})
  get_filename_component(chip_name ${chip_file} NAME_WE)
  file(READ ${chip_file} chip_json)
  string(APPEND NANOTUNE_BUILTIN_CHIPS "{\"${chip_name}\", R\"nanotune_chip(${chip_json})nanotune_chip\"},\n")
  set_property(DIRECTORY APPEND PROPERTY CMAKE_CONFIGURE_DEPENDS ${chip_file})
endforeach()
file(CONFIGURE OUTPUT ${CMAKE_CURRENT_BINARY_DIR}/generated/builtin_chips.inc
     CONTENT "${NANOTUNE_BUILTIN_CHIPS}" @ONLY)
target_include_directories(nanotune_gapmodel PRIVATE ${CMAKE_CURRENT_BINARY_DIR}/generated)
install(FILES ${NANOTUNE_CHIP_FILES} DESTINATION ${CMAKE_INSTALL_DATADIR}/nanotune/chips COMPONENT runtime)
