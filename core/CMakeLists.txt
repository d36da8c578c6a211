# core: the float path, one library per module. Each may depend only on the modules
# listed before it (scripts/check_layering.py checks the includes against these lists).

nanotune_add_module(NAME util DIR ${CMAKE_CURRENT_SOURCE_DIR}/util
  SOURCES atomic_file.cc cpu_isa.cc csv.cc mpi_world.cc)
# Only mpi_world.cc sees MPI (core/util/mpi_world.h): the rest of the project does not
# depend on it.
if(MPI_C_FOUND)
  # The library files themselves rather than MPI::MPI_C, so that a consumer of the
  # installed package links them without having to enable C and find MPI.
  target_link_libraries(nanotune_util PRIVATE ${MPI_C_LIBRARIES})
  target_include_directories(nanotune_util SYSTEM PRIVATE ${MPI_C_INCLUDE_DIRS})
  set_source_files_properties(${CMAKE_CURRENT_SOURCE_DIR}/util/mpi_world.cc PROPERTIES
    # The C API only: Open MPI's deprecated C++ bindings would need libmpi_cxx.
    COMPILE_DEFINITIONS "NANOTUNE_HAVE_MPI=1;OMPI_SKIP_MPICXX=1;MPICH_SKIP_MPICXX=1")
endif()

nanotune_add_module(NAME nn DIR ${CMAKE_CURRENT_SOURCE_DIR}/nn
  SOURCES finetune_mode.cc model.cc model_spec.cc network.cc onnx_io.cc tensor.cc
          internal/activation.cc internal/batch_norm.cc internal/conv2d.cc
          internal/conv_kernels.cc internal/linear.cc internal/pool_rows.cc internal/simple_layers.cc
          internal/kernel_table.cc internal/kernels_avx512.cc internal/kernels_avx2.cc
          internal/kernels_portable.cc
  PUBLIC_DEPS nanotune::util Eigen3::Eigen
  PRIVATE_DEPS OpenMP::OpenMP_CXX onnx onnx_proto protobuf::libprotobuf)
target_compile_definitions(nanotune_nn PRIVATE ONNX_ML=1 ONNX_NAMESPACE=onnx)

nanotune_add_module(NAME geometry DIR ${CMAKE_CURRENT_SOURCE_DIR}/geometry
  SOURCES state_consistency.cc
  PUBLIC_DEPS Eigen3::Eigen Ceres::ceres)

nanotune_add_module(NAME data DIR ${CMAKE_CURRENT_SOURCE_DIR}/data
  SOURCES acquisition.cc augmentation.cc flight_info.cc flight_log.cc frame_tensor.cc
          label_setup.cc lcm_messages.cc metrics.cc paired_bootstrap.cc
  PUBLIC_DEPS nanotune::geometry nanotune::nn nanotune::util nanotune::lcm_types opencv_core
  PRIVATE_DEPS opencv_imgproc opencv_imgcodecs)

nanotune_add_module(NAME sim DIR ${CMAKE_CURRENT_SOURCE_DIR}/sim
  SOURCES camera.cc domain.cc motion.cc odometry.cc person.cc renderer.cc room.cc
          preset_ranks.cc sensor.cc simulator.cc texture.cc
  PUBLIC_DEPS nanotune::data nanotune::geometry nanotune::util opencv_core
  PRIVATE_DEPS opencv_imgproc OpenMP::OpenMP_CXX)

nanotune_add_module(NAME train DIR ${CMAKE_CURRENT_SOURCE_DIR}/train
  SOURCES candidate_check.cc checkpoint.cc finetune.cc method_choice.cc optimizer.cc pose_loss.cc pretrain.cc shard_sum.cc trainer.cc
  PUBLIC_DEPS nanotune::data nanotune::geometry nanotune::nn nanotune::util
  PRIVATE_DEPS OpenMP::OpenMP_CXX)

nanotune_add_module(NAME report DIR ${CMAKE_CURRENT_SOURCE_DIR}/report
  SOURCES markdown.cc plot.cc statistics.cc
  PUBLIC_DEPS nanotune::util opencv_core
  PRIVATE_DEPS opencv_imgproc opencv_imgcodecs)

nanotune_add_module(NAME experiments DIR ${CMAKE_CURRENT_SOURCE_DIR}/experiments
  SOURCES experiment.cc input_digest.cc mpi_ranks.cc ranks.cc results.cc runner.cc summary.cc
  PUBLIC_DEPS nanotune::data nanotune::nn nanotune::report nanotune::train nanotune::util
  PRIVATE_DEPS OpenSSL::Crypto)

# Run-time CPU dispatch: each level's kernels in their own unit with their own target
# flags (cmake/NanotuneIsa.cmake); everything else is baseline x86-64.
nanotune_isa_sources(
  AVX512 ${CMAKE_CURRENT_SOURCE_DIR}/nn/internal/kernels_avx512.cc
  AVX2 ${CMAKE_CURRENT_SOURCE_DIR}/nn/internal/kernels_avx2.cc)
