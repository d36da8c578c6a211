# cmake -DBUILD_DIR=... -DPREFIX=... -P install.cmake : a fresh install into PREFIX.
file(REMOVE_RECURSE ${PREFIX})
execute_process(COMMAND ${CMAKE_COMMAND} --install ${BUILD_DIR} --prefix ${PREFIX}
                RESULT_VARIABLE result)
if(NOT result EQUAL 0)
  message(FATAL_ERROR "cmake --install failed: ${result}")
endif()
foreach(expected bin/nanotune share/nanotune/models/frontnet_sim.onnx share/nanotune/chips/gap8.json
        include/nanotune/core/nn/network.h include/nanotune/nanotune_msgs/image_t.hpp
        lib/python3/dist-packages/nanotune_msgs/__init__.py)
  if(NOT EXISTS ${PREFIX}/${expected})
    message(FATAL_ERROR "the install lacks ${expected}")
  endif()
endforeach()
file(GLOB_RECURSE internal ${PREFIX}/include/nanotune/*/internal/*)
if(internal)
  message(FATAL_ERROR "internal headers were installed: ${internal}")
endif()
