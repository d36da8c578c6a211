#!/usr/bin/env bash
# nanotune against PyTorch, side by side in one run (issue 13's comparison): for each
# CPU level (avx512 if the CPU has it, avx2) and each fine-tuning method, `nanotune
# bench train` and scripts/bench_pytorch.py with PyTorch forced to the same level, in
# both of PyTorch's memory formats; then batch-1 inference. Prints one line per
# figure and a summary table (nanotune / the faster PyTorch format).
#
#   [REPEATS=N] scripts/bench_vs_pytorch.sh [PYTHON] [NANOTUNE]
# PYTHON: an interpreter with torch (default: $NANOTUNE_TORCH_PYTHON, else python3);
# NANOTUNE: the binary (default: build/apps/nanotune). Each figure is the best of
# REPEATS runs (default 3), since a shared VM moves single runs by 10-30%.
# Take it on a quiet machine: another job on the cores changes the figures.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
python="${1:-${NANOTUNE_TORCH_PYTHON:-python3}}"
nanotune="${2:-$root/build/apps/nanotune}"
"$python" -c "import torch" 2>/dev/null || { echo "bench_vs_pytorch: $python has no torch" >&2; exit 2; }
[ -x "$nanotune" ] || { echo "bench_vs_pytorch: no nanotune binary at $nanotune (build first)" >&2; exit 2; }

levels="avx2"
info=$("$nanotune" info --json)
if grep -q '"detected_isa": *"avx512"' <<<"$info"; then levels="avx512 avx2"; fi

repeats="${REPEATS:-3}"
fps() { sed -n 's/.*"frames_per_s": *\([0-9.]*\).*/\1/p' | head -1; }
ms() { sed -n 's/.*"ms_per_frame": *\([0-9.]*\).*/\1/p' | head -1; }
torch_env() {  # PyTorch forced down to AVX2 (oneDNN's ISA cap, ATen's kernels); else its own choice
  if [ "$1" = avx2 ]; then echo "ONEDNN_MAX_CPU_ISA=AVX2 ATEN_CPU_CAPABILITY=avx2"; fi
}
best_of() {  # best_of max|min COMMAND...: the best figure of $repeats runs of COMMAND
  local sense=$1 best="" value
  shift
  for _ in $(seq "$repeats"); do
    value=$("$@")
    best=$(awk -v a="$best" -v b="$value" -v s="$sense" \
      'BEGIN { if (a == "" || (s == "max" ? b > a : b < a)) print b; else print a }')
  done
  echo "$best"
}
ours_train() { NANOTUNE_ISA=$1 "$nanotune" bench train --method "$2" --batch 32 --threads 2 | tr -d '\n' | fps; }
theirs_train() {
  env $(torch_env "$1") "$python" "$root/scripts/bench_pytorch.py" train --method "$2" --batch 32 --threads 2 \
    --memory-format "$3" 2>/dev/null | tr -d '\n' | fps
}
ours_infer() { NANOTUNE_ISA=$1 "$nanotune" bench infer --batch 1 --threads 1 | tr -d '\n' | ms; }
theirs_infer() {
  env $(torch_env "$1") "$python" "$root/scripts/bench_pytorch.py" infer --batch 1 --threads 1 \
    --memory-format "$2" 2>/dev/null | tr -d '\n' | ms
}
summary=()
for level in $levels; do
  for method in all bn fc bias bias_fc; do
    ours=$(best_of max ours_train "$level" "$method")
    best=0
    for format in channels_last contiguous; do
      theirs=$(best_of max theirs_train "$level" "$method" "$format")
      echo "train $level $method pytorch-$format $theirs frames/s"
      best=$(awk -v a="$best" -v b="$theirs" 'BEGIN { print (b > a ? b : a) }')
    done
    echo "train $level $method nanotune $ours frames/s"
    summary+=("$(printf '%-7s %-8s %9.0f %9.0f %6.2fx' "$level" "$method" "$ours" "$best" \
      "$(awk -v a="$ours" -v b="$best" 'BEGIN { print a / b }')")")
  done
  ours=$(best_of min ours_infer "$level")
  best=1e9
  for format in channels_last contiguous; do
    theirs=$(best_of min theirs_infer "$level" "$format")
    echo "infer $level pytorch-$format $theirs ms/frame"
    best=$(awk -v a="$best" -v b="$theirs" 'BEGIN { print (b < a ? b : a) }')
  done
  echo "infer $level nanotune $ours ms/frame"
  summary+=("$(printf '%-7s %-8s %9.3f %9.3f %6.2fx' "$level" "infer" "$ours" "$best" \
    "$(awk -v a="$ours" -v b="$best" 'BEGIN { print b / a }')")")
done
echo
echo "train: frames/s, batch 32, 2 threads; infer: ms/frame, batch 1, 1 thread; pytorch: its faster format"
echo "level   method    nanotune   pytorch  speed-up"
printf '%s\n' "${summary[@]}"
