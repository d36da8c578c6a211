# libFuzzer targets (clang only; scripts/fuzz.sh builds them in build-fuzz/ with the
# sources instrumented: CMAKE_CXX_FLAGS=-fsanitize=fuzzer-no-link,address,undefined).
# Every target is added with nanotune_add_fuzzer(name source libs...).
function(nanotune_add_fuzzer name source)
  add_executable(${name} ${source})
  target_link_libraries(${name} PRIVATE ${ARGN})
  target_compile_options(${name} PRIVATE -fsanitize=fuzzer)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
endfunction()

# The readers under test and what they use (nn, the flight log and frame readers,
# util), so that a fuzz build compiles a third of core. When core is split into
# module targets, link nanotune::nn / nanotune::data instead.
file(GLOB fuzz_reader_sources CONFIGURE_DEPENDS
  ${CMAKE_SOURCE_DIR}/core/nn/*.cc ${CMAKE_SOURCE_DIR}/core/nn/internal/*.cc ${CMAKE_SOURCE_DIR}/core/util/*.cc)
list(APPEND fuzz_reader_sources
  ${CMAKE_SOURCE_DIR}/core/data/flight_log.cc ${CMAKE_SOURCE_DIR}/core/data/frame_tensor.cc)
add_library(nanotune_fuzz_readers STATIC ${fuzz_reader_sources})
target_link_libraries(nanotune_fuzz_readers
  PUBLIC nanotune_flags nanotune_lcm_types Eigen3::Eigen ${OpenCV_LIBS} OpenMP::OpenMP_CXX
  PRIVATE onnx onnx_proto protobuf::libprotobuf)
target_include_directories(nanotune_fuzz_readers SYSTEM PUBLIC ${OpenCV_INCLUDE_DIRS})
target_compile_definitions(nanotune_fuzz_readers PRIVATE ONNX_ML=1 ONNX_NAMESPACE=onnx)

nanotune_add_fuzzer(onnx_import_fuzz onnx_import_fuzz.cc nanotune_fuzz_readers)
nanotune_add_fuzzer(flight_log_fuzz flight_log_fuzz.cc nanotune_fuzz_readers)
nanotune_add_fuzzer(png_folder_fuzz png_folder_fuzz.cc nanotune_fuzz_readers)
