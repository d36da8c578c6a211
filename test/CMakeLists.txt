# One GoogleTest executable per module: test/<folder>/*_test.cc -> test_<folder>, linked
# to the one library it tests (and what that library exposes). test/common holds the
# helpers several suites share; test/apps runs the `nanotune` executable itself.
find_package(GTest REQUIRED)
include(GoogleTest)

add_library(nanotune_test_common STATIC common/flight_test_util.cc)
target_link_libraries(nanotune_test_common PUBLIC nanotune::data nanotune_lcm_types opencv_imgproc
  PRIVATE nanotune_flags)
target_include_directories(nanotune_test_common PUBLIC ${PROJECT_SOURCE_DIR})

# folder -> the library it tests
set(NANOTUNE_TESTED_core_util nanotune::util)
set(NANOTUNE_TESTED_core_nn nanotune::nn)
set(NANOTUNE_TESTED_core_geometry nanotune::geometry)
set(NANOTUNE_TESTED_core_data nanotune::data)
set(NANOTUNE_TESTED_core_sim nanotune::sim)
set(NANOTUNE_TESTED_core_train nanotune::train)
set(NANOTUNE_TESTED_core_report nanotune::report)
set(NANOTUNE_TESTED_core_experiments nanotune::experiments)
set(NANOTUNE_TESTED_quant nanotune::quant)
set(NANOTUNE_TESTED_gapmodel nanotune::gapmodel)
set(NANOTUNE_TESTED_services nanotune::services)
# flights to replay through the daemon; the integer trainer an int8 fine-tune must match
set(NANOTUNE_TEST_HELPERS_services nanotune::sim nanotune::quant)
set(NANOTUNE_TEST_HELPERS_quant nanotune::sim opencv_dnn)  # flights to calibrate on; OpenCV reads the export
# what else a suite needs to make its inputs or check its outputs: independent oracles
# (OpenCV's dnn runs our ONNX export), or higher modules that write a real input file
set(NANOTUNE_TEST_HELPERS_core_nn opencv_dnn opencv_imgcodecs)
set(NANOTUNE_TEST_HELPERS_core_data opencv_imgcodecs)  # encodes the frames the PNG reader is given
set(NANOTUNE_TEST_HELPERS_gapmodel nanotune::experiments)  # a real results.csv for plan --results
# runs the executable; makes its input flights with the simulator, checks what it wrote
set(NANOTUNE_TESTED_apps nanotune::sim nanotune::train)

file(GLOB NANOTUNE_TEST_DIRS LIST_DIRECTORIES true CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*)
foreach(dir ${NANOTUNE_TEST_DIRS})
  if(NOT IS_DIRECTORY ${dir})
    continue()
  endif()
  get_filename_component(module ${dir} NAME)
  file(GLOB sources CONFIGURE_DEPENDS ${dir}/*_test.cc)
  if(NOT sources)
    continue()
  endif()
  if(NOT DEFINED NANOTUNE_TESTED_${module})
    message(FATAL_ERROR "test/${module}: add it to the folder -> library table in test/CMakeLists.txt")
  endif()
  file(GLOB helpers CONFIGURE_DEPENDS ${dir}/*_util.cc)
  add_executable(test_${module} ${sources} ${helpers})
  target_link_libraries(test_${module} PRIVATE ${NANOTUNE_TESTED_${module}} ${NANOTUNE_TEST_HELPERS_${module}}
    nanotune_test_common nanotune_flags
    GTest::gtest GTest::gtest_main GTest::gmock nlohmann_json::nlohmann_json)
  target_compile_definitions(test_${module} PRIVATE
    NANOTUNE_BINARY_DIR="${CMAKE_BINARY_DIR}" NANOTUNE_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    NANOTUNE_SHARED_DIR="${NANOTUNE_SHARED_DIR}")
  set_target_properties(test_${module} PROPERTIES UNITY_BUILD ${NANOTUNE_UNITY_BUILD} UNITY_BUILD_BATCH_SIZE 0)
  gtest_discover_tests(test_${module} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 900)
endforeach()

# The 60 s soak of the daemon on a hostile bus (`bench daemon --soak`): with another
# test on the two cores it drops frames, so it runs alone, and once (it has no CPU-level
# code of its own).
if(TARGET test_services)
  add_executable(test_services_soak services/daemon_soak.cc)
  target_link_libraries(test_services_soak PRIVATE nanotune::services nanotune::sim nanotune_test_common nanotune_flags
    GTest::gtest GTest::gtest_main nlohmann_json::nlohmann_json)
  target_compile_definitions(test_services_soak PRIVATE
    NANOTUNE_BINARY_DIR="${CMAKE_BINARY_DIR}" NANOTUNE_SOURCE_DIR="${PROJECT_SOURCE_DIR}"
    NANOTUNE_SHARED_DIR="${NANOTUNE_SHARED_DIR}")
  add_dependencies(test_services_soak nanotune)
  add_test(NAME daemon_soak COMMAND test_services_soak)
  set_tests_properties(daemon_soak PROPERTIES RUN_SERIAL TRUE TIMEOUT 600)
endif()

# Every suite and what they run, in one target (scripts/sanitize.sh builds just this).
set(NANOTUNE_TEST_SUITES)
foreach(dir ${NANOTUNE_TEST_DIRS})
  get_filename_component(module ${dir} NAME)
  if(TARGET test_${module})
    list(APPEND NANOTUNE_TEST_SUITES test_${module})
  endif()
endforeach()
if(TARGET test_services_soak)
  list(APPEND NANOTUNE_TEST_SUITES test_services_soak)
endif()
add_custom_target(nanotune_tests DEPENDS ${NANOTUNE_TEST_SUITES} nanotune)

# Suites that run the binary build it first, always (a stale binary is never tested).
foreach(suite test_apps test_services)
  if(TARGET ${suite})
    add_dependencies(${suite} nanotune)
  endif()
endforeach()

# `mpirun -n 2 nanotune experiment ...` must write what the serial command writes.
if(MPI_C_FOUND AND MPIEXEC_EXECUTABLE)
  add_test(NAME experiment_mpi_matches_serial
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/core_experiments/mpi_matches_serial.sh
            $<TARGET_FILE:nanotune> ${MPIEXEC_EXECUTABLE})
  set_tests_properties(experiment_mpi_matches_serial PROPERTIES TIMEOUT 600)
  # `mpirun -n 2 nanotune pretrain|simulate` against one process, and --resume.
  add_test(NAME pretrain_mpi_matches_shards
    COMMAND bash ${CMAKE_CURRENT_SOURCE_DIR}/core_train/pretrain_mpi.sh
            $<TARGET_FILE:nanotune> ${MPIEXEC_EXECUTABLE})
  set_tests_properties(pretrain_mpi_matches_shards PROPERTIES TIMEOUT 600)
endif()

# test/quant/no_float_test.cc disassembles the integer-only library.
if(TARGET test_quant)
  target_compile_definitions(test_quant PRIVATE
    NANOTUNE_QUANT_INT_ARCHIVE="$<TARGET_FILE:nanotune_quant_int>"
    NANOTUNE_OBJDUMP="${CMAKE_OBJDUMP}" NANOTUNE_NM="${CMAKE_NM}")
  add_dependencies(test_quant nanotune_quant_int)
endif()

# libFuzzer targets and their smoke runs: clang only, in the sanitizer build folder
# (scripts/sanitize.sh, scripts/fuzz.sh).
option(NANOTUNE_BUILD_FUZZERS "Build the libFuzzer targets of test/fuzz (clang; see scripts/fuzz.sh)" OFF)
if(NANOTUNE_BUILD_FUZZERS)
  add_subdirectory(fuzz)
endif()

# The suites of the modules with CPU-level code (the float kernels of core/nn, the
# integer kernels and trainer of quant) once more per lower CPU level (NANOTUNE_ISA set),
# and the float kernel units' symbol check (cmake/NanotuneIsa.cmake). The other suites,
# core/train's among them, reach those kernels only through core/nn, whose suite checks
# every level's kernels against one reference, so their reruns tested nothing new.
nanotune_isa_tests(nanotune_nn test_core_nn test_quant)

include(${CMAKE_CURRENT_SOURCE_DIR}/package/tests.cmake)
