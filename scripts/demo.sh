#!/usr/bin/env bash
# Builds nanotune and runs its main job, `nanotune demo`, on built-in defaults. Says
# which step it is in, and how far the build has got, while the details go to a log.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
mkdir -p "$root/build"
log="$root/build/build.log"
: > "$log"
fail() {
  tail -n 40 "$log"
  echo "nanotune: $1 failed; the whole log is build/build.log" >&2
  exit 1
}
echo "nanotune: 1/3 installing the Debian packages that are missing (apt; log: build/build.log)..."
"$root/scripts/install_deps.sh" >> "$log" 2>&1 || fail "installing the packages"
echo "nanotune: 2/3 building (Release, $(nproc) cores)..."
# Ninja's "[done/total]" lines, shown as one updating line on a terminal and every
# tenth on a pipe.
show_progress() {
  local last=-1
  while IFS= read -r line; do
    printf '%s\n' "$line" >> "$log"
    if [[ "$line" =~ ^\[([0-9]+)/([0-9]+)\] ]]; then
      local percent=$(( 100 * BASH_REMATCH[1] / BASH_REMATCH[2] ))
      if [ -t 1 ]; then
        printf '\r  %d/%d build steps (%d%%)' "${BASH_REMATCH[1]}" "${BASH_REMATCH[2]}" "$percent"
      elif (( percent / 10 != last / 10 )); then
        echo "  ${percent}% of ${BASH_REMATCH[2]} build steps"
      fi
      last=$percent
    fi
  done
  if [ -t 1 ]; then echo; fi
}
if ! "$root/scripts/build.sh" 2>&1 | show_progress; then fail "the build"; fi
echo "nanotune: 3/3 running nanotune demo"
exec "$root/build/apps/nanotune" demo "$@"
