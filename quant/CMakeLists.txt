# quant: the integer-only GAP8 trainer (nanotune_quant_int: integer arithmetic only,
# checked by test/quant/no_float_test.cc) and its float side (nanotune_quant: the
# quantizer, the model file, the fine-tune driver). docs/quant.md.
file(GLOB NANOTUNE_QUANT_INT_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/int/*.cc)
add_library(nanotune_quant_int STATIC ${NANOTUNE_QUANT_INT_SOURCES})
target_link_libraries(nanotune_quant_int PUBLIC nanotune_core)

file(GLOB NANOTUNE_QUANT_SOURCES CONFIGURE_DEPENDS ${CMAKE_CURRENT_SOURCE_DIR}/*.cc)
if(NANOTUNE_QUANT_SOURCES)
  add_library(nanotune_quant ${NANOTUNE_QUANT_SOURCES})
  find_package(ZLIB REQUIRED)
  target_link_libraries(nanotune_quant PUBLIC nanotune_quant_int nanotune_core PRIVATE ZLIB::ZLIB)
else()
  add_library(nanotune_quant INTERFACE)
  target_link_libraries(nanotune_quant INTERFACE nanotune_quant_int nanotune_core)
endif()
