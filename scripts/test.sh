#!/usr/bin/env bash
# Builds nanotune and runs the whole GoogleTest suite through ctest, with the package
# tests (install, consumer project, Python bindings, and the .deb installed with apt);
# then the suite again under AddressSanitizer + UndefinedBehaviorSanitizer, with a
# smoke run of every fuzz target (scripts/sanitize.sh); and the integer trainer's RISC-V
# check (scripts/riscv_check.sh). Fails if any fails.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
"$root/scripts/build.sh" -DNANOTUNE_TEST_DEB=ON
status=0
(cd "$root/build" && ctest --output-on-failure -j 2 --timeout 900) || status=1
# The integer trainer on RISC-V under qemu (no F/D instruction, x86's digests): seconds warm.
echo "nanotune: the integer trainer on rv64 under qemu-riscv64"
"$root/scripts/riscv_check.sh" "$root/build" || status=1
echo "nanotune: the suite under AddressSanitizer + UndefinedBehaviorSanitizer, and the fuzz smoke runs"
"$root/scripts/sanitize.sh" || status=1
exit $status
