# core: the float path (nn, train, geometry, data, sim). One library; each
# subfolder is a module with its own public headers and tests in test/core_<module>.
file(GLOB_RECURSE NANOTUNE_CORE_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
add_library(nanotune_core ${NANOTUNE_CORE_SOURCES})
target_link_libraries(nanotune_core
  PUBLIC nanotune_flags nanotune_lcm_types Eigen3::Eigen ${OpenCV_LIBS} Ceres::ceres OpenMP::OpenMP_CXX
  PRIVATE onnx onnx_proto protobuf::libprotobuf OpenSSL::Crypto)
# Only core/experiments/mpi_ranks.cc sees MPI; the rest of the library does not depend on it.
if(MPI_C_FOUND)
  target_link_libraries(nanotune_core PRIVATE MPI::MPI_C)
  set_source_files_properties(${CMAKE_CURRENT_SOURCE_DIR}/experiments/mpi_ranks.cc PROPERTIES
    # The C API only: Open MPI's deprecated C++ bindings would need libmpi_cxx.
    COMPILE_DEFINITIONS "NANOTUNE_HAVE_MPI=1;OMPI_SKIP_MPICXX=1;MPICH_SKIP_MPICXX=1")
endif()
target_include_directories(nanotune_core SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
target_compile_definitions(nanotune_core PRIVATE ONNX_ML=1 ONNX_NAMESPACE=onnx)
