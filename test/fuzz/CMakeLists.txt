# libFuzzer targets (clang only; scripts/fuzz.sh builds them in build-fuzz/ with the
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
foreach(decoder command_verifier cpx daemon_status_decode image_decode mocap_decode odometry_decode
        pose_estimate_decode)
  nanotune_add_fuzzer(services_${decoder}_fuzz services_${decoder}_fuzz.cc nanotune::services)
endforeach()
get_property(fuzzers GLOBAL PROPERTY NANOTUNE_FUZZERS)
add_custom_target(nanotune_fuzzers DEPENDS ${fuzzers})
