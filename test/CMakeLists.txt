# One GoogleTest executable per folder: test/<module>/*_test.cc -> test_<module>.
find_package(GTest REQUIRED)
include(GoogleTest)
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
  file(GLOB helpers CONFIGURE_DEPENDS ${dir}/*_util.cc)
  add_executable(test_${module} ${sources} ${helpers})
  target_link_libraries(test_${module} PRIVATE nanotune_services nanotune_gapmodel nanotune_quant
    nanotune_core GTest::gtest GTest::gtest_main GTest::gmock nlohmann_json::nlohmann_json)
  target_compile_definitions(test_${module} PRIVATE NANOTUNE_BINARY_DIR="${CMAKE_BINARY_DIR}")
  gtest_discover_tests(test_${module} DISCOVERY_TIMEOUT 60 PROPERTIES TIMEOUT 900)
endforeach()

# The float kernels' suites once more per lower CPU level, and the kernel units'
# symbol check (cmake/NanotuneIsa.cmake).
nanotune_isa_tests(nanotune_core test_core_nn test_core_train)
