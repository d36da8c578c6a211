"""The odometry of a nanotune flight log, read with the generated nanotune_msgs bindings.

The LCM log format (lcm-logger) is read directly: sync word, event number, timestamp,
channel and data lengths, channel, data. Only the bindings are needed, not the lcm module.
"""
import struct

from nanotune_msgs import odometry_t

_SYNC = 0xEDA1DA01
_HEADER = struct.Struct(">IqqII")
ODOMETRY_CHANNEL = "NANOTUNE_ODOMETRY"


def read_odometry(path, channel=ODOMETRY_CHANNEL):
    """Every odometry_t of `channel` in the log, in log order; raises ValueError on a bad log."""
    samples = []
    with open(path, "rb") as log:
        while True:
            header = log.read(_HEADER.size)
            if not header:
                break
            if len(header) < _HEADER.size:
                raise ValueError("%s: truncated event header" % path)
            sync, _, _, channel_len, data_len = _HEADER.unpack(header)
            if sync != _SYNC:
                raise ValueError("%s: bad sync word 0x%08x; not an LCM log" % (path, sync))
            name = log.read(channel_len).decode("utf-8", "replace")
            data = log.read(data_len)
            if len(data) < data_len:
                raise ValueError("%s: truncated event on %s" % (path, name))
            if name == channel:
                samples.append(odometry_t.decode(data))
    if not samples:
        raise ValueError("%s: no %s messages" % (path, channel))
    for previous, sample in zip(samples, samples[1:]):
        if sample.utime <= previous.utime:
            raise ValueError("%s: odometry utimes not increasing at %d" % (path, sample.utime))
    return samples
