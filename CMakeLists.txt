cmake_minimum_required(VERSION 3.25)
project(nanotune VERSION 0.1.0 LANGUAGES C CXX)

set(CMAKE_CXX_STANDARD 20)
set(CMAKE_CXX_STANDARD_REQUIRED ON)
set(CMAKE_CXX_EXTENSIONS OFF)
set(CMAKE_EXPORT_COMPILE_COMMANDS ON)
if(NOT CMAKE_BUILD_TYPE AND NOT CMAKE_CONFIGURATION_TYPES)
  set(CMAKE_BUILD_TYPE Release CACHE STRING "Build type" FORCE)
endif()

# Off by default: the kernels pick the CPU's level at run time (cmake/NanotuneIsa.cmake),
# so one binary (and the package) is fast on every x86-64.
option(NANOTUNE_NATIVE "Compile everything for the build machine's CPU (-march=native)" OFF)
option(NANOTUNE_SANITIZE "Build with AddressSanitizer and UndefinedBehaviorSanitizer" OFF)
option(NANOTUNE_BUILD_TESTS "Build the GoogleTest suites" ON)

# Where the paper, the reference model and the design notes live (read-only).
set(NANOTUNE_SHARED_DIR "${CMAKE_SOURCE_DIR}/../shared" CACHE PATH "The shared/ folder")

find_package(Eigen3 3.4 REQUIRED NO_MODULE)
find_package(OpenCV 4 REQUIRED COMPONENTS core imgproc imgcodecs dnn)
find_package(Ceres 2.1 REQUIRED)
find_package(ONNX REQUIRED)
find_package(Protobuf REQUIRED)
find_package(OpenMP REQUIRED)
find_package(PkgConfig REQUIRED)
pkg_check_modules(LCM REQUIRED IMPORTED_TARGET lcm)
find_package(CLI11 REQUIRED)
find_package(nlohmann_json 3 REQUIRED)

# Flags for the project's own code only (third-party headers are SYSTEM includes).
add_library(nanotune_flags INTERFACE)
target_compile_options(nanotune_flags INTERFACE -Wall -Wextra -Wpedantic -Wno-sign-compare
  # GCC 12 reports false "may be used uninitialized" inside Eigen's AVX-512 intrinsics.
  -Wno-maybe-uninitialized)
if(NANOTUNE_NATIVE)
  target_compile_options(nanotune_flags INTERFACE -march=native)
endif()
if(NANOTUNE_SANITIZE)
  target_compile_options(nanotune_flags INTERFACE -fsanitize=address,undefined -fno-omit-frame-pointer)
  target_link_options(nanotune_flags INTERFACE -fsanitize=address,undefined)
endif()
target_include_directories(nanotune_flags INTERFACE ${CMAKE_SOURCE_DIR})
target_compile_definitions(nanotune_flags INTERFACE
  NANOTUNE_SOURCE_DIR="${CMAKE_SOURCE_DIR}"
  NANOTUNE_SHARED_DIR="${NANOTUNE_SHARED_DIR}")

include(cmake/Lcm.cmake)
include(cmake/NanotuneIsa.cmake)

add_subdirectory(lcm_types)
add_subdirectory(core)
add_subdirectory(quant)
add_subdirectory(gapmodel)
add_subdirectory(services)
add_subdirectory(apps)

if(NANOTUNE_BUILD_TESTS)
  enable_testing()
  add_subdirectory(test)
endif()
