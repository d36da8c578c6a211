# Run-time CPU dispatch (core/nn/internal/kernel_table.h): each level's kernels are
# one translation unit compiled with that level's target flags; everything else is
# baseline x86-64 (unless NANOTUNE_NATIVE). Call from the CMakeLists.txt that adds
# the sources to their target (source properties are per directory).
set(NANOTUNE_ISA_AVX512_FLAGS -mavx512f -mavx512bw -mavx512dq -mavx512vl -mavx512vnni -mbmi2 -mfma)
set(NANOTUNE_ISA_AVX2_FLAGS -mavx2 -mfma -mbmi2)

# nanotune_isa_sources(<avx512 sources> AVX2 <avx2 sources>): sets the flags (portable
# sources need none).
function(nanotune_isa_sources)
  cmake_parse_arguments(ISA "" "" "AVX512;AVX2" ${ARGN})
  if(ISA_AVX512)
    set_source_files_properties(${ISA_AVX512} PROPERTIES COMPILE_OPTIONS "${NANOTUNE_ISA_AVX512_FLAGS}")
  endif()
  if(ISA_AVX2)
    set_source_files_properties(${ISA_AVX2} PROPERTIES COMPILE_OPTIONS "${NANOTUNE_ISA_AVX2_FLAGS}")
  endif()
endfunction()

# The CPU levels the build machine has (from /proc/cpuinfo), highest first: the levels
# the per-level test runs below can use here.
function(nanotune_build_machine_isas out)
  set(levels portable)
  if(EXISTS /proc/cpuinfo)
    file(STRINGS /proc/cpuinfo flags REGEX "^flags" LIMIT_COUNT 1)
    set(avx2 TRUE)
    foreach(flag avx2 fma bmi2)
      if(NOT flags MATCHES " ${flag}( |$)")
        set(avx2 FALSE)
      endif()
    endforeach()
    set(avx512 ${avx2})
    foreach(flag avx512f avx512bw avx512dq avx512vl avx512_vnni)
      if(NOT flags MATCHES " ${flag}( |$)")
        set(avx512 FALSE)
      endif()
    endforeach()
    if(avx2)
      list(PREPEND levels avx2)
    endif()
    if(avx512)
      list(PREPEND levels avx512)
    endif()
  endif()
  set(${out} ${levels} PARENT_SCOPE)
endfunction()

# Registers the GoogleTest binary `target` once more per CPU level below the machine's
# best (which the plain run already uses), with NANOTUNE_ISA set and the test names
# suffixed ".isa_<level>"; and the symbol check of the kernel units of `library`.
function(nanotune_isa_tests library)
  nanotune_build_machine_isas(levels)
  list(REMOVE_AT levels 0)
  foreach(target ${ARGN})
    foreach(level ${levels})
      gtest_discover_tests(${target} TEST_SUFFIX ".isa_${level}" DISCOVERY_TIMEOUT 60
        PROPERTIES TIMEOUT 900 ENVIRONMENT NANOTUNE_ISA=${level} LABELS isa_${level})
    endforeach()
  endforeach()
  if(NOT TEST isa_symbols)
    add_test(NAME isa_symbols COMMAND ${CMAKE_SOURCE_DIR}/cmake/check_isa_symbols.sh $<TARGET_OBJECTS:${library}>
      COMMAND_EXPAND_LISTS)
  endif()
endfunction()
