# libFuzzer targets (clang only; scripts/fuzz.sh builds them in build-fuzz/ with the
# whole project instrumented: CMAKE_CXX_FLAGS=-fsanitize=fuzzer-no-link,address,undefined).
# Every target is added with nanotune_add_fuzzer(name source libs...).
function(nanotune_add_fuzzer name source)
  add_executable(${name} ${source})
  target_link_libraries(${name} PRIVATE ${ARGN})
  target_compile_options(${name} PRIVATE -fsanitize=fuzzer)
  target_link_options(${name} PRIVATE -fsanitize=fuzzer)
endfunction()

nanotune_add_fuzzer(onnx_import_fuzz onnx_import_fuzz.cc nanotune_core)
nanotune_add_fuzzer(flight_log_fuzz flight_log_fuzz.cc nanotune_core)
nanotune_add_fuzzer(png_folder_fuzz png_folder_fuzz.cc nanotune_core)
