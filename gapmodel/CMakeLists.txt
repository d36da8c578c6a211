file(GLOB_RECURSE NANOTUNE_GAPMODEL_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
if(NANOTUNE_GAPMODEL_SOURCES)
  add_library(nanotune_gapmodel ${NANOTUNE_GAPMODEL_SOURCES})
else()
  # Nothing here yet: an interface target keeps the dependency graph stable.
  add_library(nanotune_gapmodel INTERFACE)
endif()
if(NANOTUNE_GAPMODEL_SOURCES)
  target_link_libraries(nanotune_gapmodel PUBLIC nanotune_core nlohmann_json::nlohmann_json)
  # The built-in chip descriptions are the JSON files in chips/, embedded at build
  # time so that `--soc gap8|gap9` works wherever the binary runs. Editing a file
  # re-runs the configure step.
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
else()
  target_link_libraries(nanotune_gapmodel INTERFACE nanotune_core)
endif()
