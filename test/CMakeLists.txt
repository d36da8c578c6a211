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

# test/quant/no_float_test.cc disassembles the integer-only library.
if(TARGET test_quant)
  target_compile_definitions(test_quant PRIVATE
    NANOTUNE_QUANT_INT_ARCHIVE="$<TARGET_FILE:nanotune_quant_int>"
    NANOTUNE_OBJDUMP="${CMAKE_OBJDUMP}" NANOTUNE_NM="${CMAKE_NM}")
  add_dependencies(test_quant nanotune_quant_int)
endif()
