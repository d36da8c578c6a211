#!/usr/bin/env bash
# Configures build-asan/ (clang, AddressSanitizer + UndefinedBehaviorSanitizer, the
# sources instrumented for libFuzzer too, Release at -O1) and builds the given targets
# there. One folder serves the sanitized test suite (scripts/sanitize.sh) and the
# fuzz targets (scripts/fuzz.sh). Usage: scripts/sanitized_build.sh TARGET...
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build="$root/build-asan"
mkdir -p "$build"
"$root/scripts/install_deps.sh"
launcher=()
if command -v ccache > /dev/null 2>&1; then
  export CCACHE_BASEDIR="$root"
  launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache -DCMAKE_C_COMPILER_LAUNCHER=ccache)
fi
# NANOTUNE_SANITIZE puts ASan + UBSan on the project's own targets; fuzzer-no-link adds
# the coverage libFuzzer steers by (harmless for the test executables).
flags="-fsanitize=fuzzer-no-link -fno-omit-frame-pointer -gline-tables-only"
cmake -S "$root" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=Release \
  -DCMAKE_C_COMPILER=clang -DCMAKE_CXX_COMPILER=clang++ "${launcher[@]}" \
  -DCMAKE_CXX_FLAGS="$flags" -DCMAKE_C_FLAGS="$flags" \
  -DCMAKE_CXX_FLAGS_RELEASE="-O1 -DNDEBUG" -DCMAKE_C_FLAGS_RELEASE="-O1 -DNDEBUG" \
  -DNANOTUNE_SANITIZE=ON -DNANOTUNE_BUILD_FUZZERS=ON -DNANOTUNE_NATIVE=OFF > "$build/cmake.log"
# gtest discovery runs the suites while building: the same sanitizer options as ctest.
export ASAN_OPTIONS="${ASAN_OPTIONS:-detect_leaks=0:strict_string_checks=1}"
export UBSAN_OPTIONS="${UBSAN_OPTIONS:-print_stacktrace=1:halt_on_error=1}"
cmake --build "$build" -j "$(nproc)" --target "$@"
