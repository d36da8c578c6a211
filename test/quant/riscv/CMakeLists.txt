# The integer trainer (nanotune_quant_int's sources) and a digest driver for RISC-V
# (rv64gc Linux, the user-mode proxy for GAP8's RV32IMC: docs/quant.md), built with
# cmake/riscv64-linux-gnu.cmake by scripts/riscv_check.sh. A project of its own: the
# main build needs Eigen, OpenCV, LCM and the rest, which Debian has not for riscv64;
# the integer path needs only these sources and the C++ library.
cmake_minimum_required(VERSION 3.20)
project(nanotune_riscv_int CXX)
set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
get_filename_component(ROOT ${CMAKE_CURRENT_SOURCE_DIR}/../../.. ABSOLUTE)
find_package(OpenMP REQUIRED)

# What the integer path runs: quant/int (kernels_levels_other_cpu.cc stands in for the
# AVX2 and AVX-512 units, x86 intrinsics) and the method rules and ISA choice it calls.
add_library(nanotune_quant_int_rv STATIC
  ${ROOT}/quant/int/augment.cc ${ROOT}/quant/int/batch.cc ${ROOT}/quant/int/ieee.cc
  ${ROOT}/quant/int/int_model.cc ${ROOT}/quant/int/int_trainer.cc ${ROOT}/quant/int/kernels.cc
  ${ROOT}/quant/int/kernels_levels_other_cpu.cc
  ${ROOT}/quant/int/learning_rates.cc ${ROOT}/quant/int/losses.cc ${ROOT}/quant/int/optimizer.cc
  ${ROOT}/quant/int/trig.cc
  ${ROOT}/core/nn/finetune_mode.cc ${ROOT}/core/util/cpu_isa.cc)
target_include_directories(nanotune_quant_int_rv PUBLIC ${ROOT})
target_compile_options(nanotune_quant_int_rv PRIVATE -O2 -Wall -Wextra -Wno-sign-compare)
target_link_libraries(nanotune_quant_int_rv PUBLIC OpenMP::OpenMP_CXX)

# Builds the model description (host-side: ModelSpecBuilder checks its float ratios).
add_library(nanotune_spec_rv STATIC ${ROOT}/core/nn/model_spec.cc)
target_include_directories(nanotune_spec_rv PUBLIC ${ROOT})

add_executable(step_digests_rv step_digests_main.cc)
target_link_libraries(step_digests_rv PRIVATE nanotune_quant_int_rv nanotune_spec_rv)
