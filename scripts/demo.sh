#!/usr/bin/env bash
# Builds nanotune and runs its main job, `nanotune demo`, on built-in defaults.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
mkdir -p "$root/build"
echo "nanotune: installing what is missing and building (log: build/build.log)..."
if ! "$root/scripts/build.sh" > "$root/build/build.log" 2>&1; then
  tail -n 40 "$root/build/build.log"
  echo "nanotune: the build failed; the whole log is build/build.log" >&2
  exit 1
fi
exec "$root/build/apps/nanotune" demo "$@"
