#!/usr/bin/env bash
# The test suite under AddressSanitizer + UndefinedBehaviorSanitizer (clang, in
# build-asan/, see scripts/sanitized_build.sh), with a short smoke run of every fuzz
# target (ctest label `fuzz`). Extra arguments go to ctest, e.g. scripts/sanitize.sh
# -R core_train. Left out, each because the main gcc run keeps it and it adds nothing a
# sanitizer could see here:
# - properties of the optimised gcc build rather than of the code: the per-ISA reruns,
#   the package and MPI tests, the disassembly check of the integer library, and the
#   kernel units' symbol check (UBSan emits typeinfo for the function types it checks);
# - margins measured on the gcc build's numbers (the integer vs float gradient
#   agreement, the daemon's health residuals): clang's floating-point results are not
#   bit-identical to gcc's, so those margins do not carry over;
# - the longest runs of code that other tests here run on smaller inputs (their time
#   under ASan in brackets):
#   the statistical checks of simulated flights' label ranges and still intervals (100 s;
#   they render nothing the other simulator tests do not), the 32-channel layer against
#   its double reference at every level (213 s; the smaller layer cases and
#   FrontnetGradientTest's real shapes run the same kernels), the integer fine-tune's
#   bits at every level and thread count (178 s; QuantKernels runs every level's kernels,
#   the other IntFineTune tests the loop), two whole demos (215 s), the daemon's
#   cross-process cycle with a SIGKILL (171 s) and the Crazyflie bridge's flights through
#   cflib (145 s): their fine-tunes are the worker's and the CLI's, and the bytes they
#   pass (LCM messages, logs, commands, model files) go through the readers the fuzz
#   targets and DaemonHostile drive here.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
# OpenMP's thread pool and LCM's globals are not leaks of ours (the fuzz tests turn
# leak detection back on for the readers they drive).
export ASAN_OPTIONS="detect_leaks=0:strict_string_checks=1"
export UBSAN_OPTIONS="print_stacktrace=1:halt_on_error=1"
"$root/scripts/sanitized_build.sh" nanotune_tests nanotune_fuzzers
cd "$root/build-asan"
ctest --output-on-failure -j "$(nproc)" --timeout 1800 -LE '^isa_' -E '^package\.|^experiment_mpi|^pretrain_mpi|^NoFloat\.|^isa_symbols$|^GradientTest\.|^DaemonHealth\.|^SimFlightTest\.(LabelsSpanTheExpectedRanges|FieldSubjectsHaveStillIntervalsAndAlsoMove)$|^AllLayers/LayerGradientTest\.ForwardAndGradientsMatchDoubleReference/conv3x3_s2_p1_cin32_bias( |$)|^IntFineTune\.EveryLevelAndThreadCountFineTunesToTheSameBits$|^CliTest\.DemoPrintsTheChecksVerdictBesideEachModel$|^DaemonCrossProcess\.CommandDrivenCycleLowersTheMaeAndSurvivesASigkill$|^CrazyflieBridge\.' "$@"
