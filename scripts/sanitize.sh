#!/usr/bin/env bash
# Builds nanotune with AddressSanitizer + UndefinedBehaviorSanitizer
# (-DNANOTUNE_SANITIZE=ON, Release at -O1 to stay lean) in build-asan/ and runs the
# test suite there. Extra arguments go to ctest, e.g. scripts/sanitize.sh -R core_train.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build="$root/build-asan"
mkdir -p "$build"
"$root/scripts/install_deps.sh"
launcher=()
command -v ccache > /dev/null && launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache -DCMAKE_C_COMPILER_LAUNCHER=ccache)
cmake -S "$root" -B "$build" -G Ninja -DCMAKE_BUILD_TYPE=Release -DCMAKE_CXX_FLAGS_RELEASE="-O1 -DNDEBUG" \
  -DCMAKE_C_FLAGS_RELEASE="-O1 -DNDEBUG" -DNANOTUNE_SANITIZE=ON "${launcher[@]}" > "$build/cmake.log"
cmake --build "$build" -j "$(nproc)"
cd "$build"
# OpenMP's thread pool and LCM's globals are not leaks of ours.
export ASAN_OPTIONS="detect_leaks=0:abort_on_error=0:strict_string_checks=1"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
ctest --output-on-failure -j "$(nproc)" --timeout 3600 "$@"
