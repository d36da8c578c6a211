#!/usr/bin/env bash
# Builds nanotune and runs the whole GoogleTest suite through ctest, with the package
# tests (install, consumer project, Python bindings, and the .deb installed with apt).
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
"$root/scripts/build.sh" -DNANOTUNE_TEST_DEB=ON
cd "$root/build"
ctest --output-on-failure -j 2 --timeout 900
