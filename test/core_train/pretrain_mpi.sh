#!/usr/bin/env bash
# Data-parallel pretraining and the parallel world under `mpirun -n 2` (oversubscribed,
# loopback), against one process:
#   1. `mpirun -n 2 nanotune pretrain` writes the model `pretrain --shards 2` writes, byte
#      for byte, and the same losses and validation errors (and with --shards 3, two
#      shards on one rank, the model of --shards 3);
#   2. a run stopped after epoch 1 (under mpirun) and resumed (in one process, --shards 2)
#      ends with the bytes of the straight run;
#   3. `mpirun -n 2 nanotune simulate --preset pretrain` writes the files one process writes.
# Tiny on purpose: a 6 s training flight, 2 epochs of batches of 8, 1 thread per rank.
# Usage: pretrain_mpi.sh NANOTUNE MPIEXEC
set -euo pipefail
nanotune=$1
mpiexec=$2
[ -x "$nanotune" ] || { echo "FAIL: no nanotune binary at $nanotune"; exit 1; }
work=$(mktemp -d "${TMPDIR:-/tmp}/nanotune_pretrain_mpi.XXXXXX")
trap 'rm -rf "$work"' EXIT
mpi=("$mpiexec" -n 2 --allow-run-as-root --oversubscribe)
# Under a sanitized build, Open MPI's own allocations that live until exit are not ours.
export ASAN_OPTIONS="${ASAN_OPTIONS:+$ASAN_OPTIONS:}detect_leaks=0"
status=0
fail() { echo "FAIL: $*"; status=1; }

"$nanotune" simulate --domain sim --duration 6 --rate 4 --seed 5 --threads 1 --out "$work/train.lcmlog" >/dev/null
"$nanotune" simulate --domain sim --duration 3 --rate 4 --seed 6 --threads 1 --out "$work/val.lcmlog" >/dev/null
args=(pretrain --train "$work/train.lcmlog" --val "$work/val.lcmlog" --epochs 2 --batch 8 --seed 3 --threads 1)

# The per-epoch numbers that must agree (not the timings).
numbers() {
  python3 -c 'import json,sys; r=json.load(open(sys.argv[1])); print(r["best_epoch"], [(e["loss"], e["val_mae"]) for e in r["history"]])' "$1"
}
same_run() {  # $1 $2: two --out paths
  if cmp -s "$1" "$2"; then echo "ok: $3: the models are identical"; else fail "$3: the models differ"; fi
  if [ "$(numbers "$1.json")" == "$(numbers "$2.json")" ]; then
    echo "ok: $3: the same losses and validation errors"
  else
    fail "$3: the records differ"; numbers "$1.json"; numbers "$2.json"
  fi
}

"$nanotune" "${args[@]}" --shards 2 --out "$work/serial.onnx" 2>"$work/serial.log"
"${mpi[@]}" "$nanotune" "${args[@]}" --out "$work/mpi.onnx" 2>"$work/mpi.log"
grep -q '"ranks": 2' "$work/mpi.onnx.json" || fail "the MPI run did not run on 2 ranks"
grep -q '"shards": 2' "$work/mpi.onnx.json" || fail "the MPI run did not default to 2 shards"
same_run "$work/serial.onnx" "$work/mpi.onnx" "mpirun -n 2 vs --shards 2"
[ ! -e "$work/mpi.onnx.ckpt" ] || fail "a complete run left its checkpoint"
# Uneven: rank 0 holds shard 0, rank 1 shards 1 and 2.
"$nanotune" "${args[@]}" --shards 3 --out "$work/serial3.onnx" 2>"$work/serial3.log"
"${mpi[@]}" "$nanotune" "${args[@]}" --shards 3 --out "$work/mpi3.onnx" 2>"$work/mpi3.log"
same_run "$work/serial3.onnx" "$work/mpi3.onnx" "mpirun -n 2 --shards 3 vs --shards 3"

"${mpi[@]}" "$nanotune" "${args[@]}" --stop-after-epochs 1 --out "$work/resumed.onnx" >"$work/stop.out" 2>"$work/stop.log"
[ -s "$work/resumed.onnx.ckpt" ] || fail "no checkpoint after epoch 1"
[ ! -e "$work/resumed.onnx" ] || fail "a stopped run wrote its final model"
"$nanotune" "${args[@]}" --shards 2 --resume --out "$work/resumed.onnx" 2>"$work/resume.log"
same_run "$work/serial.onnx" "$work/resumed.onnx" "stopped after epoch 1 and resumed"
if "$nanotune" "${args[@]}" --shards 2 --out "$work/resumed.onnx" --resume 2>"$work/again.log"; then
  fail "--resume without a checkpoint was accepted"
fi

sim=(simulate --preset pretrain --segments 2 --seed 9 --threads 1)
"$nanotune" "${sim[@]}" --out "$work/world_serial" >/dev/null 2>&1
"${mpi[@]}" "$nanotune" "${sim[@]}" --out "$work/world_mpi" >"$work/world_mpi.out" 2>"$work/world_mpi.log"
for f in sim_train.lcmlog sim_val.lcmlog; do
  if cmp -s "$work/world_serial/$f" "$work/world_mpi/$f"; then echo "ok: simulate: $f identical"; else fail "simulate: $f differs"; fi
done
[ "$(grep -c "frames" "$work/world_mpi.out")" -eq 2 ] || { fail "simulate under mpirun printed other than rank 0's 2 summaries"; cat "$work/world_mpi.out"; }

if [ $status -eq 0 ]; then echo "1 passed, 0 failed"; else echo "0 passed, 1 failed"; fi
exit $status
