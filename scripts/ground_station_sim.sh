#!/usr/bin/env bash
# The whole ground station of docs/hardware.md on a fake Crazyflie, on this machine:
# the LCM relay, the daemon, `bridge crazyflie` on `bridge crazyflie-sim` (which plays a
# simulated field flight's odometry over udp:// as the drone would), the flight's frames
# by `bridge frames-sim` in step with it (as `bridge aideck` would publish them), a collection,
# and a fine-tune. Everything runs in real time: the flight takes its duration.
# usage: scripts/ground_station_sim.sh [BUILD_DIR] [SECONDS]   (defaults: build, 150)
# Needs a Python with cflib: $NANOTUNE_PYTHON, else BUILD_DIR/crazyflie_venv is made.
set -euo pipefail
root="$(cd "$(dirname "$0")/.." && pwd)"
build="$(cd "${1:-$root/build}" && pwd)"
seconds="${2:-150}"
nanotune="$build/apps/nanotune"
[ -x "$nanotune" ] || { echo "ground_station_sim: build nanotune first ($nanotune is missing)" >&2; exit 1; }
work="$(mktemp -d /tmp/nanotune_ground_station.XXXXXX)"
echo "ground_station_sim: working in $work"

if [ -z "${NANOTUNE_PYTHON:-}" ]; then
  venv="$build/crazyflie_venv"
  if ! "$venv/bin/python" -c "import cflib" 2>/dev/null; then
    echo "ground_station_sim: making $venv with cflib (pip)"
    python3 -m venv --system-site-packages "$venv" && "$venv/bin/python" -m pip install -q cflib
  fi
  export NANOTUNE_PYTHON="$venv/bin/python"
fi

pids=()
cleanup() { for pid in "${pids[@]}"; do kill "$pid" 2>/dev/null || true; done; wait 2>/dev/null || true; }
trap cleanup EXIT

port_tcp=7723 port_udp=19851
url="tcpq://127.0.0.1:$port_tcp"
"$nanotune" simulate --domain field --duration "$seconds" --seed 17 --out "$work/flight.lcmlog" 2>/dev/null
head -c 48 /dev/urandom | od -An -tx1 | tr -d ' \n' > "$work/key" && chmod 600 "$work/key"

java -cp /usr/share/java/lcm.jar lcm.lcm.TCPService "$port_tcp" > "$work/relay.log" 2>&1 & pids+=($!)
sleep 3
"$nanotune" daemon --model "$build/share/nanotune/models/frontnet_sim.onnx" --lcm "$url" --state-dir "$work/state" --key-file "$work/key" --threads 2 \
  > "$work/daemon.log" 2>&1 & pids+=($!)
command=("$nanotune" command --lcm "$url" --key-file "$work/key")
for _ in $(seq 30); do "${command[@]}" status --timeout 2 > /dev/null 2>&1 && break; done  # the daemon is up
"$nanotune" bridge crazyflie-sim --flight "$work/flight.lcmlog" --port "$port_udp" > "$work/fake.log" 2>&1 & pids+=($!)
fake=$!
"${command[@]}" collect --args "{\"duration_s\": $((seconds - 2))}" --timeout $((seconds + 120)) \
  > "$work/collect.json" 2> "$work/collect.log" & collect=$!
sleep 2
"$nanotune" bridge crazyflie --uri "udp://127.0.0.1:$port_udp" --lcm "$url" --stats "$work/bridge_stats.json" \
  > "$work/bridge.log" 2>&1 & pids+=($!)
bridge=$!
# The fake starts playing when the bridge starts its log block; the frames (and the
# motion capture) follow on the same host clock, from the start utime it prints.
for _ in $(seq 200); do grep -q '"playing"' "$work/fake.log" && break; sleep 0.05; done
start=$(sed -n 's/.*"playing", "start_utime": \([0-9]*\).*/\1/p' "$work/fake.log")
[ -n "$start" ] || { echo "ground_station_sim: the bridge never logged; see $work" >&2; exit 1; }
"$nanotune" bridge frames-sim --flight "$work/flight.lcmlog" --lcm "$url" --start-utime "$start" 2> "$work/frames.log"
wait "$collect" || { echo "ground_station_sim: collect failed; see $work/collect.log" >&2; exit 1; }
wait "$fake" || true
kill "$bridge" && wait "$bridge" || true
echo "ground_station_sim: bridge: $(tail -n 1 "$work/bridge.log")"
echo "ground_station_sim: collected: $(cat "$work/collect.json")"
# The daemon's check may refuse the candidate (a short flight has few labelled frames):
# that is an answer too, printed; only a passed candidate is swapped in.
if "${command[@]}" finetune --args '{"method": "bn", "labels": "t32+sc128", "epochs": 12, "dt": 2}' --timeout 900 \
  > "$work/finetune.json" 2> "$work/finetune.log"; then
  echo "ground_station_sim: fine-tuned: $(grep '"message"' "$work/finetune.json" | head -n 1)"
  "${command[@]}" swap > "$work/swap.json" 2> "$work/swap.log" || { echo "ground_station_sim: swap failed; see $work" >&2; exit 1; }
  echo "ground_station_sim: swapped: $(grep '"model_id"' "$work/swap.json" | head -n 1)"
else
  echo "ground_station_sim: fine-tune not passed: $(grep '"message"' "$work/finetune.json" | head -n 1)"
fi
