# The Crazyflie bridge's Python package (docs/hardware.md), where the executable looks for
# it (apps/nanotune/python_parts.h): <build>/share/nanotune/python in the build tree (a
# copy, so the build tree works as an install would) and <prefix>/share/nanotune/python.
set(package_dir ${PROJECT_BINARY_DIR}/share/nanotune/python/nanotune_crazyflie)
file(GLOB sources CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/nanotune_crazyflie/*.py)
set(copies "")
foreach(file ${sources})
  get_filename_component(name ${file} NAME)
  add_custom_command(OUTPUT ${package_dir}/${name}
    COMMAND ${CMAKE_COMMAND} -E copy_if_different ${file} ${package_dir}/${name}
    DEPENDS ${file} VERBATIM)
  list(APPEND copies ${package_dir}/${name})
endforeach()
add_custom_target(nanotune_crazyflie_python ALL DEPENDS ${copies})
# Whatever links the services (the executable, the tests) has the package beside it.
add_dependencies(nanotune_services nanotune_crazyflie_python)
install(FILES ${sources} DESTINATION ${CMAKE_INSTALL_DATADIR}/nanotune/python/nanotune_crazyflie COMPONENT runtime)
