# nanotune_add_module(NAME <name> SOURCES ... [PUBLIC_DEPS ...] [PRIVATE_DEPS ...])
#
# One library per module: target nanotune_<name>, alias and exported name
# nanotune::<name>. The dependency lists spell out the allowed direction of the layering
# (scripts/check_layering.py checks the includes against them). The module's public
# headers are the .h files of its folder; those under internal/ are not installed.
function(nanotune_add_module)
  cmake_parse_arguments(ARG "" "NAME;DIR" "SOURCES;PUBLIC_DEPS;PRIVATE_DEPS" ${ARGN})
  set(target nanotune_${ARG_NAME})
  if(NOT ARG_DIR)
    set(ARG_DIR ${CMAKE_CURRENT_SOURCE_DIR})
  endif()
  list(TRANSFORM ARG_SOURCES PREPEND ${ARG_DIR}/)
  add_library(${target} ${ARG_SOURCES})
  add_library(nanotune::${ARG_NAME} ALIAS ${target})
  set_target_properties(${target} PROPERTIES EXPORT_NAME ${ARG_NAME} POSITION_INDEPENDENT_CODE ON)
  target_include_directories(${target} PUBLIC
    $<BUILD_INTERFACE:${PROJECT_SOURCE_DIR}>
    $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}/nanotune>)
  target_link_libraries(${target} PUBLIC ${ARG_PUBLIC_DEPS} PRIVATE $<BUILD_INTERFACE:nanotune_flags> ${ARG_PRIVATE_DEPS})
  file(RELATIVE_PATH rel ${PROJECT_SOURCE_DIR} ${ARG_DIR})
  file(GLOB headers ${ARG_DIR}/*.h)
  install(FILES ${headers} DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/nanotune/${rel} COMPONENT dev)
  install(TARGETS ${target} EXPORT nanotuneTargets
          ARCHIVE DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT dev
          LIBRARY DESTINATION ${CMAKE_INSTALL_LIBDIR} COMPONENT runtime)
  set_property(GLOBAL APPEND PROPERTY NANOTUNE_MODULES ${target})
endfunction()
