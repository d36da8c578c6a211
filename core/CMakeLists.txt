# core: the float path (nn, train, geometry, data, sim). One library; each
# subfolder is a module with its own public headers and tests in test/core_<module>.
file(GLOB_RECURSE NANOTUNE_CORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
add_library(nanotune_core ${NANOTUNE_CORE_SOURCES})
target_link_libraries(nanotune_core
  PUBLIC nanotune_flags nanotune_lcm_types Eigen3::Eigen ${OpenCV_LIBS} Ceres::ceres OpenMP::OpenMP_CXX
  PRIVATE onnx onnx_proto protobuf::libprotobuf)
target_include_directories(nanotune_core SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
target_compile_definitions(nanotune_core PRIVATE ONNX_ML=1 ONNX_NAMESPACE=onnx)

# --- Run-time CPU dispatch: per-level kernel units (cmake/NanotuneIsa.cmake) --------
# Keep with the target that builds core/nn/internal/ when core is split into modules.
nanotune_isa_sources(
  AVX512 ${CMAKE_CURRENT_SOURCE_DIR}/nn/internal/kernels_avx512.cc
  AVX2 ${CMAKE_CURRENT_SOURCE_DIR}/nn/internal/kernels_avx2.cc)
# ------------------------------------------------------------------------------------
