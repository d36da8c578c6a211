# The shipped sim-pretrained model, where the executable looks for it: the build tree's
# share/nanotune/models (so build/apps/nanotune finds it as an installed one would) and
# <prefix>/share/nanotune/models. The build tree also gets the real PULP-Frontnet from
# shared/, when present, for the experiments' real-world reference row.
set(NANOTUNE_BUILD_DATA_DIR ${PROJECT_BINARY_DIR}/share/nanotune)
set(shipped ${CMAKE_CURRENT_SOURCE_DIR}/frontnet_sim.onnx ${CMAKE_CURRENT_SOURCE_DIR}/frontnet_sim.onnx.json)
set(copies "")
foreach(file ${shipped})
  get_filename_component(name ${file} NAME)
  add_custom_command(OUTPUT ${NANOTUNE_BUILD_DATA_DIR}/models/${name}
    COMMAND ${CMAKE_COMMAND} -E copy_if_different ${file} ${NANOTUNE_BUILD_DATA_DIR}/models/${name}
    DEPENDS ${file} VERBATIM)
  list(APPEND copies ${NANOTUNE_BUILD_DATA_DIR}/models/${name})
endforeach()
set(real ${NANOTUNE_SHARED_DIR}/models/frontnet160x32.onnx)
if(EXISTS ${real})
  add_custom_command(OUTPUT ${NANOTUNE_BUILD_DATA_DIR}/models/frontnet160x32.onnx
    COMMAND ${CMAKE_COMMAND} -E copy_if_different ${real} ${NANOTUNE_BUILD_DATA_DIR}/models/frontnet160x32.onnx
    DEPENDS ${real} VERBATIM)
  list(APPEND copies ${NANOTUNE_BUILD_DATA_DIR}/models/frontnet160x32.onnx)
endif()
add_custom_target(nanotune_shipped_data ALL DEPENDS ${copies})
install(FILES ${shipped} README.md DESTINATION ${CMAKE_INSTALL_DATADIR}/nanotune/models COMPONENT runtime)
add_dependencies(nanotune nanotune_shipped_data)
