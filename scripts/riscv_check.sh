#!/usr/bin/env bash
# The integer (GAP8) trainer on RISC-V: cross-builds quant/int and a digest driver for
# rv64gc Linux (cmake/riscv64-linux-gnu.cmake, test/quant/riscv/), checks that no
# integer object holds an F or D extension instruction, runs three training steps of
# every method under qemu-riscv64 and compares the digests with the x86 build's at
# every CPU level it has (IntTrainer.DigestsAtTheLevelInUse). What this proves for
# GAP8's RV32IMC and what not: docs/quant.md, "RISC-V".
#   scripts/riscv_check.sh [X86_BUILD_DIR]   (default build/; needs its test_quant)
# Needs g++-riscv64-linux-gnu and qemu-user (scripts/install_deps.sh).
set -euo pipefail
root=$(cd "$(dirname "$0")/.." && pwd)
x86_build=$(realpath "${1:-$root/build}")
rv_build="$x86_build/riscv"
sysroot=/usr/riscv64-linux-gnu
for tool in riscv64-linux-gnu-g++ riscv64-linux-gnu-objdump riscv64-linux-gnu-ar qemu-riscv64; do
  command -v "$tool" >/dev/null || { echo "riscv_check: $tool missing (scripts/install_deps.sh)" >&2; exit 1; }
done
[[ -x "$x86_build/test/test_quant" ]] || { echo "riscv_check: no $x86_build/test/test_quant (build it first)" >&2; exit 1; }

launcher=()
command -v ccache >/dev/null && launcher=(-DCMAKE_CXX_COMPILER_LAUNCHER=ccache)
# Quiet when it works; the whole log, and a line saying which step, when it does not.
quietly() {  # quietly WHAT COMMAND...
  local what=$1 log
  shift
  log=$("$@" 2>&1) && return 0
  printf '%s\n' "$log" >&2
  echo "riscv_check: the rv64 $what failed (above)" >&2
  exit 1
}
quietly configuration env CCACHE_BASEDIR="$root" cmake -S "$root/test/quant/riscv" -B "$rv_build" -G Ninja \
  -DCMAKE_BUILD_TYPE=Release -DCMAKE_TOOLCHAIN_FILE="$root/cmake/riscv64-linux-gnu.cmake" "${launcher[@]}"
quietly build env CCACHE_BASEDIR="$root" cmake --build "$rv_build" -j "${JOBS:-2}"

# 1. No F or D instruction in any integer object (on RISC-V every such mnemonic starts
# with f, compressed ones with c.f; fence is the base ISA's). The objects are the
# library's members, what the driver links, not the build folder's .o files (a source
# dropped from the library leaves its old object there).
members="$rv_build/members"
rm -rf "$members" && mkdir -p "$members"
(cd "$members" && riscv64-linux-gnu-ar x "$rv_build/libnanotune_quant_int_rv.a")
objects=$(find "$members" -name '*.o' | sort)
listed=$(riscv64-linux-gnu-ar t "$rv_build/libnanotune_quant_int_rv.a" | wc -l)
[[ $(wc -w <<<"$objects") == "$listed" ]] || {
  echo "riscv_check: the library lists $listed members but $(wc -w <<<"$objects") were extracted (two of one name?)" >&2
  exit 1
}
total=0
failed=0
for o in $objects; do
  listing=$(riscv64-linux-gnu-objdump -d --no-show-raw-insn "$o")
  instructions=$(grep -cP '^\s+[0-9a-f]+:\s+\S' <<<"$listing" || true)
  float_lines=$(grep -P '^\s+[0-9a-f]+:\s+(c\.)?f(?!ence)[a-z]' <<<"$listing" || true)
  total=$((total + instructions))
  if [[ -n "$float_lines" ]]; then
    echo "riscv_check: F/D instructions in $(basename "$o"):" >&2
    head -5 <<<"$float_lines" >&2
    failed=1
  fi
done
[[ $failed == 0 ]] || exit 1
echo "riscv_check: $(wc -w <<<"$objects") integer objects, $total rv64 instructions, no F or D instruction"

# 2. The same digests under qemu-riscv64 as on x86 at every level this CPU has.
riscv=$(qemu-riscv64 -L "$sysroot" "$rv_build/step_digests_rv" | grep '^DIGEST')
[[ $(wc -l <<<"$riscv") == 5 ]] || { echo "riscv_check: the driver printed $(wc -l <<<"$riscv") digests, not 5" >&2; exit 1; }
for level in portable avx2 avx512; do
  out=$(NANOTUNE_PRINT_STEP_DIGESTS=1 NANOTUNE_ISA=$level "$x86_build/test/test_quant" \
        --gtest_filter=IntTrainer.DigestsAtTheLevelInUse 2>&1 || true)
  if grep -q "asks for more than this CPU has" <<<"$out"; then
    echo "riscv_check: x86 $level: not on this CPU, skipped"
    continue
  fi
  x86=$(grep '^DIGEST' <<<"$out" || true)
  if [[ "$x86" != "$riscv" ]]; then
    echo "riscv_check: x86 $level and rv64 digests differ:" >&2
    diff <(echo "$x86") <(echo "$riscv") >&2 || true
    exit 1
  fi
  echo "riscv_check: x86 $level = rv64 under qemu for all 5 methods"
done
echo "riscv_check: OK"
