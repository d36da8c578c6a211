#!/usr/bin/env bash
# Builds nanotune and runs its main job, `nanotune demo`, on built-in defaults.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
"$root/scripts/build.sh" >/dev/null
exec "$root/build/apps/nanotune" demo "$@"
