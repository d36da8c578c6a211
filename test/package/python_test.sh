#!/usr/bin/env bash
# The installed Python bindings (import nanotune_msgs) decode a flight log written by the
# installed `nanotune simulate`: every camera frame is a 160x96 GRAY8 image_t.
# usage: python_test.sh PREFIX PYTHON WORK_DIR
set -euo pipefail
prefix=$1 python=$2 work=$3
rm -rf "$work" && mkdir -p "$work"
"$prefix/bin/nanotune" simulate --domain sim --duration 2 --rate 5 --seed 3 --out "$work/flight.lcmlog" 2>/dev/null
PYTHONPATH="$prefix/lib/python3/dist-packages" "$python" - "$work/flight.lcmlog" <<'PY'
import struct, sys
import nanotune_msgs
from nanotune_msgs import image_t, odometry_t

# The LCM log format (lcm-logger): sync word, event number, timestamp, channel and data
# lengths, channel, data; read here directly so the test needs only the bindings.
counts = {}
with open(sys.argv[1], "rb") as log:
    while True:
        header = log.read(28)
        if not header:
            break
        sync, event, utime, channel_len, data_len = struct.unpack(">IqqII", header)
        assert sync == 0xEDA1DA01, hex(sync)
        channel = log.read(channel_len).decode()
        data = log.read(data_len)
        counts[channel] = counts.get(channel, 0) + 1
        if channel == "NANOTUNE_CAMERA":
            image = image_t.decode(data)
            assert (image.width, image.height) == (160, 96), (image.width, image.height)
            assert image.pixel_format == image_t.GRAY8 and len(image.data) == 160 * 96
        elif channel == "NANOTUNE_ODOMETRY":
            odometry_t.decode(data)
assert counts.get("NANOTUNE_CAMERA", 0) == 10, counts
assert counts.get("NANOTUNE_ODOMETRY", 0) == 10, counts
print("python bindings: ok", counts)
PY
