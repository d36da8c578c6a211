# quant: the integer-only GAP8 trainer (nanotune_quant_int: integer arithmetic only,
# checked by test/quant/no_float_test.cc) and its float side (nanotune_quant: the
# quantizer, the model file, the fine-tune driver). docs/quant.md.
file(GLOB NANOTUNE_QUANT_INT_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/int/*.cc)
add_library(nanotune_quant_int STATIC ${NANOTUNE_QUANT_INT_SOURCES})
target_link_libraries(nanotune_quant_int PUBLIC nanotune_core)
# Each ISA's kernels carry their own flags, selected at run time (core/util/cpu_isa.h),
# so the library runs on any x86-64 when NANOTUNE_NATIVE is off.
set_source_files_properties(${CMAKE_CURRENT_SOURCE_DIR}/int/kernels_avx512.cc PROPERTIES
  COMPILE_OPTIONS "-mavx512f;-mavx512bw;-mavx512vl;-mavx512vnni")

file(GLOB NANOTUNE_QUANT_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
if(NANOTUNE_QUANT_SOURCES)
  add_library(nanotune_quant ${NANOTUNE_QUANT_SOURCES})
  find_package(ZLIB REQUIRED)
  target_link_libraries(nanotune_quant PUBLIC nanotune_quant_int nanotune_core PRIVATE ZLIB::ZLIB)
else()
  add_library(nanotune_quant INTERFACE)
  target_link_libraries(nanotune_quant INTERFACE nanotune_quant_int nanotune_core)
endif()
