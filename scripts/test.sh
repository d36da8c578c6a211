#!/usr/bin/env bash
# Builds nanotune and runs the whole GoogleTest suite through ctest, with the package
# tests (install, consumer project, Python bindings, and the .deb installed with apt);
# then the suite again under AddressSanitizer + UndefinedBehaviorSanitizer, with a
# smoke run of every fuzz target (scripts/sanitize.sh); and the integer trainer's RISC-V
# check (scripts/riscv_check.sh). Fails if any fails, and ends with a summary of the
# steps and the names of the tests that failed: CI keeps only the tail of what is
# printed, and the first step's failures would scroll out of it.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
"$root/scripts/build.sh" -DNANOTUNE_TEST_DEB=ON
status=0
summary=()
step() {  # step NAME COMMAND...: runs the command, records its result for the summary
  local name=$1 started=$SECONDS
  shift
  if "$@"; then
    summary+=("passed  $name ($((SECONDS - started)) s)")
  else
    summary+=("FAILED  $name ($((SECONDS - started)) s)")
    status=1
  fi
}
failed_tests() {  # the tests ctest recorded as failed in build directory $1, one a line
  local log="$1/Testing/Temporary/LastTestsFailed.log"
  [[ -s "$log" ]] && sed 's/^/          /' "$log"
  return 0
}
step "gcc ctest" bash -c "cd '$root/build' && ctest --output-on-failure -j 2 --timeout 900"
# The integer trainer on RISC-V under qemu (no F/D instruction, x86's digests): seconds warm.
echo "nanotune: the integer trainer on rv64 under qemu-riscv64"
step "rv64 check" "$root/scripts/riscv_check.sh" "$root/build"
echo "nanotune: the suite under AddressSanitizer + UndefinedBehaviorSanitizer, and the fuzz smoke runs"
step "ASan+UBSan ctest and fuzz smoke" "$root/scripts/sanitize.sh"
echo "nanotune: summary"
for line in "${summary[@]}"; do
  echo "  $line"
  case $line in
    "FAILED  gcc ctest"*) failed_tests "$root/build" ;;
    "FAILED  ASan"*) failed_tests "$root/build-asan" ;;
  esac
done
exit $status
