#!/usr/bin/env bash
# The test suite under AddressSanitizer + UndefinedBehaviorSanitizer (clang, in
# build-asan/, see scripts/sanitized_build.sh), with a short smoke run of every fuzz
# target (ctest label `fuzz`). Left out, as properties of the optimised gcc build
# rather than of the code: the per-ISA reruns, the package and MPI tests, the
# disassembly check of the integer library, and the kernel units' symbol check
# (UBSan emits typeinfo for the function types it checks). Also left out: the two
# suites whose thresholds are margins measured on the gcc build's numbers (the integer
# vs float gradient agreement, the daemon's health residuals); clang's floating-point
# results are not bit-identical to gcc's, so those margins do not carry over. And the
# two statistical checks of simulated flights' label ranges and still intervals (100 s
# under ASan, the longest runs after the daemon's cross-process cycle): they render
# nothing the other simulator tests do not, and the main run keeps them. And the two
# longest numeric checks (213 s and 178 s under ASan, a quarter of the run): the 32-channel
# layer against its double reference at every level (the smaller layer cases and
# FrontnetGradientTest's real 32-128 channel shapes run the same kernels), and the
# integer fine-tune's bits at every level and thread count (QuantKernels runs every
# level's kernels in-process, the other IntFineTune tests the loop). And the demo's
# verdicts (215 s under ASan, 12 s in the main run): two whole demos, whose fine-tune,
# check and choice the finetune CLI, worker and method-choice tests run here on smaller
# sets. Extra arguments go to ctest, e.g. scripts/sanitize.sh -R core_train.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
# OpenMP's thread pool and LCM's globals are not leaks of ours (the fuzz tests turn
# leak detection back on for the readers they drive).
export ASAN_OPTIONS="detect_leaks=0:strict_string_checks=1"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
"$root/scripts/sanitized_build.sh" nanotune_tests nanotune_fuzzers
cd "$root/build-asan"
ctest --output-on-failure -j "$(nproc)" --timeout 1800 -LE '^isa_' -E '^package\.|^experiment_mpi|^pretrain_mpi|^NoFloat\.|^isa_symbols$|^GradientTest\.|^DaemonHealth\.|^SimFlightTest\.(LabelsSpanTheExpectedRanges|FieldSubjectsHaveStillIntervalsAndAlsoMove)$|^AllLayers/LayerGradientTest\.ForwardAndGradientsMatchDoubleReference/conv3x3_s2_p1_cin32_bias( |$)|^IntFineTune\.EveryLevelAndThreadCountFineTunesToTheSameBits$|^CliTest\.DemoPrintsTheChecksVerdictBesideEachModel$' "$@"
