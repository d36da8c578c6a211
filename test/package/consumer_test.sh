#!/usr/bin/env bash
# A consumer project builds against the installed package and predicts with it; the
# installed executable runs from the prefix and finds its data there.
# usage: consumer_test.sh PREFIX CONSUMER_SOURCE WORK_DIR BUILD_TREE_NANOTUNE
set -euo pipefail
prefix=$1 source=$2 work=$3 build_tree_nanotune=$4
rm -rf "$work" && mkdir -p "$work"
cmake -S "$source" -B "$work/build" -G Ninja -DCMAKE_BUILD_TYPE=Release -DCMAKE_PREFIX_PATH="$prefix" >"$work/configure.log"
cmake --build "$work/build" >"$work/build.log"
model="$prefix/share/nanotune/models/frontnet_sim.onnx"
"$work/build/consumer" "$model" >"$work/consumer.txt"
[ "$(wc -l <"$work/consumer.txt")" -eq 4 ] || { echo "consumer printed $(wc -l <"$work/consumer.txt") lines, not 4"; exit 1; }
expected="ba7816bf8f01cfea414140de5dae2223b00361a396177a9cb410ff61f20015ad
refused"
[ "$("$work/build/consumer_all_modules")" = "$expected" ] || { echo "consumer_all_modules printed something else"; exit 1; }

# The same frame through the build tree's `nanotune predict` gives the same poses.
python3 - "$work/gray.png" <<'PY'
import sys, zlib, struct
w, h = 160, 96
raw = b"".join(b"\x00" + bytes([128]) * w for _ in range(h))
def chunk(tag, data):
    return struct.pack(">I", len(data)) + tag + data + struct.pack(">I", zlib.crc32(tag + data) & 0xffffffff)
png = b"\x89PNG\r\n\x1a\n" + chunk(b"IHDR", struct.pack(">IIBBBBB", w, h, 8, 0, 0, 0, 0)) \
    + chunk(b"IDAT", zlib.compress(raw)) + chunk(b"IEND", b"")
open(sys.argv[1], "wb").write(png)
PY
mkdir -p "$work/frames" && mv "$work/gray.png" "$work/frames/gray.png"
"$build_tree_nanotune" predict --model "$model" --images "$work/frames" --out "$work/poses.csv" 2>/dev/null
python3 - "$work/consumer.txt" "$work/poses.csv" <<'PY'
import csv, sys
consumer = [float(line) for line in open(sys.argv[1])]
row = list(csv.DictReader(open(sys.argv[2])))[0]
cli = [float(row[k]) for k in ("x", "y", "z", "phi")]
worst = max(abs(a - b) for a, b in zip(consumer, cli))
assert worst < 1e-5, f"consumer {consumer} vs nanotune predict {cli}"
PY

# The installed executable finds the shipped model under the prefix, not the source tree.
NANOTUNE_DATA_DIR= "$prefix/bin/nanotune" info --json >"$work/info.json"
python3 - "$work/info.json" "$prefix" <<'PY'
import json, os, sys
info = json.load(open(sys.argv[1]))
prefix = os.path.realpath(sys.argv[2])
assert os.path.realpath(info["data_dir"]) == os.path.join(prefix, "share", "nanotune"), info["data_dir"]
assert info["shipped_model"] and os.path.realpath(info["shipped_model"]).startswith(prefix), info["shipped_model"]
PY
echo "consumer: ok"
