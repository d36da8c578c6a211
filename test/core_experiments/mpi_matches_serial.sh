#!/usr/bin/env bash
# `mpirun -n 2 nanotune experiment sweep ...` writes the same results.csv, summary.csv
# summary.md and sweep.png, byte for byte, as the same command in one process; and it resumes
# across ranks (a run cut from the file is redone, the rest reused, same bytes again).
# Tiny on purpose: two 30 s simulated flights, 8-frame sets, 1 epoch, 2 seeds.
# Usage: mpi_matches_serial.sh NANOTUNE MPIEXEC
set -euo pipefail
nanotune=$1
mpiexec=$2
[ -x "$nanotune" ] || { echo "FAIL: no nanotune binary at $nanotune"; exit 1; }
work=$(mktemp -d "${TMPDIR:-/tmp}/nanotune_mpi_test.XXXXXX")
trap 'rm -rf "$work"' EXIT

mkdir -p "$work/data"
for subject in 1 2; do
  "$nanotune" simulate --domain field --subject "$subject" --duration 30 --rate 4 --seed "$((40 + subject))" \
    --threads 1 --out "$work/data/field_subject$subject.lcmlog" >/dev/null 2>&1
done
model=$(dirname "$0")/../../models/frontnet_sim.onnx
args=(experiment sweep --data "$work/data" --model "$model" --subjects 1,2 --folds 1 --segment-s 8
      --gap-frames 4 --sizes 8 --rates 1 --lr 1e-3,3e-3 --epochs 1 --seeds 3,4 --threads 1)
mpi=("$mpiexec" -n 2 --allow-run-as-root --oversubscribe)

"$nanotune" "${args[@]}" --out "$work/serial" 2>"$work/serial.log"
"${mpi[@]}" "$nanotune" "${args[@]}" --out "$work/mpi" 2>"$work/mpi.log"

status=0
compare() {  # the serial and MPI files must be the same bytes
  for f in results.csv summary.csv summary.md sweep.png; do
    if cmp -s "$work/serial/sweep/$f" "$work/mpi/sweep/$f"; then
      echo "ok: $1 $f identical"
    else
      echo "FAIL: $1 $f differs"; diff "$work/serial/sweep/$f" "$work/mpi/sweep/$f" | head -20; status=1
    fi
  done
}
rows=$(($(wc -l <"$work/serial/sweep/results.csv") - 1))
[ "$rows" -eq 12 ] || { echo "FAIL: expected 12 rows (3 settings x 2 seeds x 2 subjects), got $rows"; status=1; }
grep -q "on 2 ranks" "$work/mpi.log" || { echo "FAIL: the MPI run did not run on 2 ranks"; cat "$work/mpi.log"; status=1; }
grep -q "\[rank 1/2\]" "$work/mpi.log" || { echo "FAIL: rank 1 ran nothing"; status=1; }
compare "fresh:"

# Resume across ranks: drop three runs' rows (the file's last three lines), run again.
head -n -3 "$work/mpi/sweep/results.csv" >"$work/cut.csv"
mv "$work/cut.csv" "$work/mpi/sweep/results.csv"
"${mpi[@]}" "$nanotune" "${args[@]}" --out "$work/mpi" 2>"$work/resume.log"
grep -q "reusing 9" "$work/resume.log" || { echo "FAIL: the resumed MPI run did not reuse 9 runs"; cat "$work/resume.log"; status=1; }
compare "resumed:"

if [ $status -eq 0 ]; then echo "1 passed, 0 failed"; else echo "0 passed, 1 failed"; fi
exit $status
