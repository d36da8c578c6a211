#!/usr/bin/env bash
# Builds the libFuzzer targets of test/fuzz with clang (ASan + UBSan, the whole project
# instrumented; build-asan/, see scripts/sanitized_build.sh), then runs each for SECONDS
# (default 20) from the seed corpus in test/fuzz/corpus/. ctest runs each for a few
# seconds (label `fuzz`); this is the longer run. Usage: scripts/fuzz.sh [SECONDS] [TARGET...]
# A crash leaves its input in build-asan/crashes/<target>/ and fails the script.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
seconds="${1:-20}"
shift || true
targets=("$@")
if [ ${#targets[@]} -eq 0 ]; then  # every target: test/fuzz/*_fuzz.cc
  for source in "$root"/test/fuzz/*_fuzz.cc; do targets+=("$(basename "$source" .cc)"); done
fi
build="$root/build-asan"
"$root/scripts/sanitized_build.sh" "${targets[@]}"

# Seeds (read-only): test/fuzz/corpus/<target>/ (a 1 s simulated flight and its PNG
# frames, made with `nanotune simulate` and `nanotune flight frames`) and the shipped
# model; new inputs go to build-asan/work/<target>/.
corpus="$root/test/fuzz/corpus"
mkdir -p "$build/seeds/onnx_import_fuzz"
cp -n "$root/models/frontnet_sim.onnx" "$build/seeds/onnx_import_fuzz/" 2> /dev/null || true
export ASAN_OPTIONS="detect_leaks=1:allocator_may_return_null=1"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
status=0
for target in "${targets[@]}"; do
  crashes="$build/crashes/$target"
  mkdir -p "$crashes" "$build/work/$target" "$corpus/$target" "$build/seeds/$target"
  echo "fuzz: $target for ${seconds}s"
  start=$(date +%s)
  # The ONNX seed is a 1.2 MB model; logs and PNGs stay small so runs stay fast.
  max_len=65536
  [ "$target" = onnx_import_fuzz ] && max_len=1500000
  if ! "$build/test/fuzz/$target" -max_total_time="$seconds" -rss_limit_mb=2048 -max_len="$max_len" \
      -timeout=10 -print_final_stats=1 -artifact_prefix="$crashes/" \
      "$build/work/$target" "$corpus/$target" "$build/seeds/$target" > "$build/$target.log" 2>&1; then
    status=1
    echo "fuzz: $target FAILED (log: $build/$target.log, input in $crashes/)"
    tail -30 "$build/$target.log"
  fi
  echo "fuzz: $target done in $(( $(date +%s) - start ))s: $(grep -Eo 'stat::number_of_executed_units: *[0-9]+' "$build/$target.log" | grep -Eo '[0-9]+$' || echo '?') runs"
done
exit $status
