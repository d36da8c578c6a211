# lcm-gen at build time. Debian's LCM ships no CMake package, so this is the rule:
#   nanotune_lcm_generate(TARGET <name> PACKAGE <lcm package> SOURCES a.lcm b.lcm ...)
# creates an INTERFACE target whose include directory holds <package>/<type>.hpp
# (C++11 bindings), and writes Python bindings beside them under python/<package>/
# (put <build>/lcm_types/lcm_gen/python on PYTHONPATH to script against them).
#
# All sources go through one lcm-gen call per language: lcm-gen --python rewrites
# the package's __init__.py on every call, so per-file commands would race in a
# parallel build and leave stale imports behind when a type is removed.
find_program(LCM_GEN_EXECUTABLE lcm-gen REQUIRED)
set(NANOTUNE_PYTHON_INSTALL_DIR lib/python3/dist-packages CACHE STRING
    "Where the Python LCM bindings are installed, relative to the prefix")

function(nanotune_lcm_generate)
  cmake_parse_arguments(ARG "" "TARGET;PACKAGE" "SOURCES" ${ARGN})
  set(out_dir ${CMAKE_CURRENT_BINARY_DIR}/lcm_gen)
  set(py_package_dir ${out_dir}/python/${ARG_PACKAGE})
  set(sources "")
  set(outputs ${py_package_dir}/__init__.py)
  foreach(src ${ARG_SOURCES})
    get_filename_component(abs ${src} ABSOLUTE)
    get_filename_component(type ${src} NAME_WE)
    list(APPEND sources ${abs})
    list(APPEND outputs ${out_dir}/${ARG_PACKAGE}/${type}.hpp ${py_package_dir}/${type}.py)
  endforeach()
  add_custom_command(
    OUTPUT ${outputs}
    COMMAND ${CMAKE_COMMAND} -E rm -rf ${py_package_dir}
    COMMAND ${LCM_GEN_EXECUTABLE} --cpp --cpp-std=c++11 --cpp-hpath ${out_dir} ${sources}
    COMMAND ${LCM_GEN_EXECUTABLE} --python --ppath ${out_dir}/python ${sources}
    DEPENDS ${sources}
    COMMENT "lcm-gen ${ARG_PACKAGE} (C++ and Python)"
    VERBATIM)
  add_custom_target(${ARG_TARGET}_gen DEPENDS ${outputs})
  add_library(${ARG_TARGET} INTERFACE)
  add_dependencies(${ARG_TARGET} ${ARG_TARGET}_gen)
  target_include_directories(${ARG_TARGET} SYSTEM INTERFACE
    $<BUILD_INTERFACE:${out_dir}> $<INSTALL_INTERFACE:${CMAKE_INSTALL_INCLUDEDIR}/nanotune>)
  target_link_libraries(${ARG_TARGET} INTERFACE PkgConfig::LCM)
  # Installed: the C++ headers beside the other public headers, the Python package where
  # Debian's python3 looks (import ${ARG_PACKAGE}).
  install(DIRECTORY ${out_dir}/${ARG_PACKAGE} DESTINATION ${CMAKE_INSTALL_INCLUDEDIR}/nanotune COMPONENT dev)
  install(DIRECTORY ${py_package_dir} DESTINATION ${NANOTUNE_PYTHON_INSTALL_DIR} COMPONENT runtime
          PATTERN "__pycache__" EXCLUDE)
endfunction()
