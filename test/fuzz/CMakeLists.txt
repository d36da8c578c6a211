# libFuzzer targets (clang only; scripts/sanitized_build.sh builds them in build-asan/ with the
# sources instrumented: CMAKE_CXX_FLAGS=-fsanitize=fuzzer-no-link,address,undefined).
# Every target is added with nanotune_add_fuzzer(name source libs...) and linked to the
# module whose reader or decoder it feeds.
function(nanotune_add_fuzzer name source)
  add_executable(${name} ${source})
  target_link_libraries(${name} PRIVATE nanotune_flags ${ARGN})
  target_compile_options(${name} PRIVATE -fsanitize=fuzzer)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
  set_property(GLOBAL APPEND PROPERTY NANOTUNE_FUZZERS ${name})
endfunction()

nanotune_add_fuzzer(onnx_import_fuzz onnx_import_fuzz.cc nanotune::nn)
nanotune_add_fuzzer(flight_log_fuzz flight_log_fuzz.cc nanotune::data)
nanotune_add_fuzzer(png_folder_fuzz png_folder_fuzz.cc nanotune::data)
nanotune_add_fuzzer(quant_model_file_fuzz quant_model_file_fuzz.cc nanotune::quant ZLIB::ZLIB)
foreach(decoder command_verifier cpx daemon_status_decode image_decode mocap_decode odometry_decode
        pose_estimate_decode intake_stream)
  nanotune_add_fuzzer(services_${decoder}_fuzz services_${decoder}_fuzz.cc nanotune::services)
endforeach()
get_property(fuzzers GLOBAL PROPERTY NANOTUNE_FUZZERS)
add_custom_target(nanotune_fuzzers DEPENDS ${fuzzers})

# A smoke run of each target in ctest (label `fuzz`): NANOTUNE_FUZZ_SMOKE_SECONDS from
# the seed corpus (test/fuzz/corpus/<target>/, read-only; the ONNX importer starts from
# the shipped model) into a fresh work folder. A crash fails the test and leaves its
# input in <build>/test/fuzz/crashes/<target>/. scripts/fuzz.sh runs them for longer.
set(NANOTUNE_FUZZ_SMOKE_SECONDS 8 CACHE STRING "Seconds of each fuzz target's ctest smoke run")
# libFuzzer draws its mutations from the clock unless given a seed: with one, every smoke
# run tries the same inputs in the same order, so a crash that fails CI fails it again.
set(NANOTUNE_FUZZ_SMOKE_SEED 1 CACHE STRING "libFuzzer -seed of the ctest smoke runs (0: from the clock)")
foreach(fuzzer ${fuzzers})
  set(work ${CMAKE_CURRENT_BINARY_DIR}/work/${fuzzer})
  set(crashes ${CMAKE_CURRENT_BINARY_DIR}/crashes/${fuzzer})
  set(seeds ${CMAKE_CURRENT_SOURCE_DIR}/corpus/${fuzzer})
  set(max_len 65536)
  if(fuzzer STREQUAL "onnx_import_fuzz")
    set(seeds ${PROJECT_SOURCE_DIR}/models)
    set(max_len 1500000)
  endif()
  file(MAKE_DIRECTORY ${work} ${crashes})
  set(corpora ${work})
  if(IS_DIRECTORY ${seeds})
    list(APPEND corpora ${seeds})
  endif()
  add_test(NAME fuzz.${fuzzer}
    COMMAND ${fuzzer} -max_total_time=${NANOTUNE_FUZZ_SMOKE_SECONDS} -rss_limit_mb=2048 -max_len=${max_len}
            -seed=${NANOTUNE_FUZZ_SMOKE_SEED} -timeout=10 -print_final_stats=1 -artifact_prefix=${crashes}/ ${corpora})
  set_tests_properties(fuzz.${fuzzer} PROPERTIES LABELS fuzz TIMEOUT 300
    ENVIRONMENT "ASAN_OPTIONS=detect_leaks=1:allocator_may_return_null=1;UBSAN_OPTIONS=print_stacktrace=1:halt_on_error=1")
endforeach()
