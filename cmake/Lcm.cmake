# lcm-gen at build time. Debian's LCM ships no CMake package, so this is the rule:
#   nanotune_lcm_generate(TARGET <name> PACKAGE <lcm package> SOURCES a.lcm b.lcm ...)
# creates an INTERFACE target whose include directory holds <package>/<type>.hpp
# (C++11 bindings), and writes Python bindings beside them under python/.
find_program(LCM_GEN_EXECUTABLE lcm-gen REQUIRED)

function(nanotune_lcm_generate)
  cmake_parse_arguments(ARG "" "TARGET;PACKAGE" "SOURCES" ${ARGN})
  set(out_dir ${CMAKE_CURRENT_BINARY_DIR}/lcm_gen)
  set(headers "")
  foreach(src ${ARG_SOURCES})
    get_filename_component(abs ${src} ABSOLUTE)
    get_filename_component(type ${src} NAME_WE)
    set(hpp ${out_dir}/${ARG_PACKAGE}/${type}.hpp)
    set(py ${out_dir}/python/${ARG_PACKAGE}/${type}.py)
    add_custom_command(
      OUTPUT ${hpp} ${py}
      COMMAND ${LCM_GEN_EXECUTABLE} --cpp --cpp-std=c++11 --cpp-hpath ${out_dir} ${abs}
      COMMAND ${LCM_GEN_EXECUTABLE} --python --ppath ${out_dir}/python ${abs}
      DEPENDS ${abs}
      COMMENT "lcm-gen ${type}.lcm"
      VERBATIM)
    list(APPEND headers ${hpp} ${py})
  endforeach()
  add_custom_target(${ARG_TARGET}_gen DEPENDS ${headers})
  add_library(${ARG_TARGET} INTERFACE)
  add_dependencies(${ARG_TARGET} ${ARG_TARGET}_gen)
  target_include_directories(${ARG_TARGET} SYSTEM INTERFACE ${out_dir})
  target_link_libraries(${ARG_TARGET} INTERFACE PkgConfig::LCM)
endfunction()
