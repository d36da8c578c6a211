cmake_minimum_required(VERSION 3.25)
project(nanotune VERSION 0.2.0 LANGUAGES C CXX
        DESCRIPTION "On-device self-supervised fine-tuning of PULP-Frontnet for nano-drones")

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
# The test suites and the CLI compile as one translation unit each: their files share
# heavy headers (GoogleTest, nlohmann-json, CLI11, Eigen, OpenCV), parsed once instead of
# once a file: a cold build on two cores took about 15 minutes before, 4 after. So names
# at namespace scope must be unique within a suite. The libraries keep a unit per file
# (their kernels carry per-file CPU flags and the integer one is disassembled by object).
option(NANOTUNE_UNITY_BUILD "Compile each test suite and the CLI as one unit" ON)

# Where the paper, the reference model and the design notes live (read-only); only the
# tests and the build tree's data folder use it, never an installed binary.
set(NANOTUNE_SHARED_DIR "${CMAKE_SOURCE_DIR}/../shared" CACHE PATH "The shared/ folder")

include(GNUInstallDirs)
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
find_package(OpenSSL REQUIRED COMPONENTS Crypto)
find_package(ZLIB REQUIRED)  # quant: the CRC-32 of the .ntq file
# Open MPI spreads `nanotune experiment` runs over ranks (mpirun, srun); without it the
# experiments run in one process and refuse to start under a launcher.
option(NANOTUNE_MPI "Build the experiments' MPI support when MPI is found" ON)
if(NANOTUNE_MPI)
  find_package(MPI COMPONENTS C)
endif()

# Flags for the project's own code only (third-party headers are SYSTEM includes);
# linked privately, so they never reach a consumer of the installed package.
add_library(nanotune_flags INTERFACE)
target_compile_options(nanotune_flags INTERFACE -Wall -Wextra -Wpedantic -Wno-sign-compare
  # An OpenMP pragma in a module that does not link OpenMP is silently serial code.
  -Werror=unknown-pragmas
  # GCC 12 reports false "may be used uninitialized" inside Eigen's AVX-512 intrinsics.
  -Wno-maybe-uninitialized)
if(NANOTUNE_NATIVE)
  target_compile_options(nanotune_flags INTERFACE -march=native)
endif()
if(NANOTUNE_SANITIZE)
  target_compile_options(nanotune_flags INTERFACE -fsanitize=address,undefined -fno-omit-frame-pointer)
  target_link_options(nanotune_flags INTERFACE -fsanitize=address,undefined)
endif()

include(cmake/Lcm.cmake)
include(cmake/NanotuneModule.cmake)
include(cmake/NanotuneIsa.cmake)

# Bottom to top: a module links only the ones before it.
add_subdirectory(lcm_types)
add_subdirectory(core)
add_subdirectory(quant)
add_subdirectory(gapmodel)
add_subdirectory(services)
add_subdirectory(apps)
add_subdirectory(models)

include(cmake/Package.cmake)

if(NANOTUNE_BUILD_TESTS)
  enable_testing()
  add_subdirectory(test)
endif()
