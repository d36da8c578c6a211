"""A fake Crazyflie that Bitcraze's cflib connects to over udp://HOST:PORT.

It speaks CRTP the way the firmware's software-in-the-loop build does over UDP (one
CRTP packet per datagram: header byte, then up to 30 bytes of payload; see cflib's
crtp/udpdriver.py) and answers what cflib asks while connecting and logging:

- link control: the "Bitcraze Crazyflie" source string and echo (pings);
- platform: the CRTP protocol version (6, so cflib uses the V2 TOC, log and param
  commands; --protocol-version 3 makes it use the V1 ones, answered too);
- log: TOC info and items with the firmware's group / variable names and types, reset,
  block create / append / delete / start / stop (V1 and V2), log data with the 24-bit
  millisecond tick since boot, each variable packed as the block fetches it;
- param: a small TOC (the estimator and the decks a Flow-deck set-up has) and reads;
- mem: no memories.

It plays the odometry of a nanotune flight log in real time in the firmware's units
(stateEstimate.x/y/z in m, .yaw in degrees, vx/vy/vz in m/s), each sample held until
the next one (no interpolation), with optional latency jitter, log-packet loss, clock
drift, a link loss and a reboot. Written from cflib's source and Bitcraze's protocol
documentation; no firmware code.
"""
import argparse
import errno
import heapq
import json
import math
import random
import select
import socket
import struct
import sys
import time
import zlib

from nanotune_crazyflie import flight_log

PORT_PARAM, PORT_MEM, PORT_LOG, PORT_PLATFORM, PORT_LINK = 0x2, 0x4, 0x5, 0xD, 0xF
MAX_PAYLOAD = 30            # CRTP_MAX_DATA_SIZE
LOG_MAX_BLOCK_BYTES = 26    # payload of a log data packet after id and tick
LOG_MAX_BLOCKS = 16
PROTOCOL_VERSION = 6

# Log TOC types (cflib LogTocElement.types): id -> (struct code, size).
LOG_TYPES = {0x01: "<B", 0x02: "<H", 0x03: "<I", 0x04: "<b", 0x05: "<h", 0x06: "<i", 0x07: "<f", 0x08: "<e"}
LOG_FLOAT, LOG_UINT8, LOG_INT8, LOG_UINT16 = 0x07, 0x01, 0x04, 0x02

# The firmware's stateEstimate group (estimator-independent, all floats) and a few
# neighbours, so the TOC looks like a drone's: (group, name, type).
LOG_TOC = [("stateEstimate", name, LOG_FLOAT)
           for name in ("x", "y", "z", "vx", "vy", "vz", "ax", "ay", "az", "roll", "pitch", "yaw")]
LOG_TOC += [("stabilizer", "roll", LOG_FLOAT), ("stabilizer", "pitch", LOG_FLOAT),
            ("stabilizer", "yaw", LOG_FLOAT), ("stabilizer", "thrust", LOG_FLOAT),
            ("pm", "vbat", LOG_FLOAT), ("pm", "state", LOG_INT8),
            ("motion", "deltaX", 0x05), ("motion", "deltaY", 0x05), ("range", "zrange", LOG_UINT16)]

# Param TOC types: 0x08 uint8; 0x40 marks read-only. (group, name, type, value)
PARAM_TOC = [("stabilizer", "estimator", 0x08, 2),   # 2: the Kalman filter the Flow deck needs
             ("deck", "bcFlow2", 0x08 | 0x40, 1),
             ("deck", "bcAI", 0x08 | 0x40, 1)]


def header_byte(port, channel):
    return (port << 4) | 0x0C | (channel & 0x3)


def toc_crc(entries):
    return zlib.crc32(repr(entries).encode()) & 0xFFFFFFFF


def encode_toc_name(group, name):
    return group.encode() + b"\0" + name.encode() + b"\0"


class Flight:
    """The flight's odometry in the firmware's units, held sample by sample."""

    def __init__(self, samples):
        self.utimes = [s.utime for s in samples]
        self.values = [{"stateEstimate.x": s.x, "stateEstimate.y": s.y, "stateEstimate.z": s.z,
                        "stateEstimate.yaw": math.degrees(s.yaw), "stateEstimate.vx": s.vx,
                        "stateEstimate.vy": s.vy, "stateEstimate.vz": s.vz} for s in samples]
        self.duration_us = self.utimes[-1] - self.utimes[0]

    def at(self, elapsed_us):
        """The latest sample at `elapsed_us` after the first one (held, not interpolated)."""
        target = self.utimes[0] + elapsed_us
        lo, hi = 0, len(self.utimes) - 1
        while lo < hi:
            mid = (lo + hi + 1) // 2
            if self.utimes[mid] <= target:
                lo = mid
            else:
                hi = mid - 1
        return self.values[lo]


class LogBlock:
    def __init__(self):
        self.variables = []   # (toc index, fetch type)
        self.period_ms = 0
        self.next_due = None  # monotonic seconds of the next sample when started

    def size(self):
        return sum(struct.calcsize(LOG_TYPES[fetch]) for _, fetch in self.variables)


class FakeCrazyflie:
    def __init__(self, flight, sock, options):
        self.flight = flight
        self.sock = sock
        self.options = options
        self.random = random.Random(options.seed)
        self.client = None
        self.blocks = {}
        self.boot_mono = time.monotonic() - options.uptime_s
        self.play_start_mono = None
        self.outgoing = []   # heap of (release time, sequence, datagram)
        self.sequence = 0
        self.last_release = 0.0
        self.rebooted = False
        self.stats = {"log_packets": 0, "lost": 0, "silenced": 0}
        self.log_toc_crc = toc_crc(LOG_TOC)
        self.param_toc_crc = toc_crc(PARAM_TOC)
        self.param_values = {i: entry[3] for i, entry in enumerate(PARAM_TOC)}

    # The clock: the tick counts ms since boot, at 1 + drift of real time.
    def tick_ms(self, mono):
        return int((mono - self.boot_mono) * 1000.0 * (1.0 + self.options.drift_ppm * 1e-6))

    def host_utime_of(self, mono):
        return int((time.time() - (time.monotonic() - mono)) * 1e6)

    def playing_for(self, mono):
        return None if self.play_start_mono is None else mono - self.play_start_mono

    def link_down(self, mono):
        """True while the simulated radio link or the reboot silences everything."""
        played = self.playing_for(mono)
        if played is None:
            return False
        o = self.options
        if o.link_loss_at is not None and o.link_loss_at <= played < o.link_loss_at + o.link_loss_for:
            return True
        return o.reboot_at is not None and o.reboot_at <= played < o.reboot_at + o.reboot_downtime

    # Sending: protocol answers go out at once, log data after its simulated latency.
    def send(self, port, channel, payload, delay_s=0.0):
        if self.client is None:
            return
        assert len(payload) <= MAX_PAYLOAD
        datagram = bytes([header_byte(port, channel)]) + bytes(payload)
        now = time.monotonic()
        if delay_s <= 0.0 and not self.outgoing:
            self.sock.sendto(datagram, self.client)
            return
        # A radio link keeps the order: nothing overtakes what was sent before it.
        release = max(now + delay_s, self.last_release)
        self.last_release = release
        self.sequence += 1
        heapq.heappush(self.outgoing, (release, self.sequence, datagram))

    def flush(self, now):
        while self.outgoing and self.outgoing[0][0] <= now:
            _, _, datagram = heapq.heappop(self.outgoing)
            if not self.link_down(now):
                self.sock.sendto(datagram, self.client)

    # Receiving.
    def handle(self, datagram, address):
        if self.link_down(time.monotonic()):
            return
        self.client = address
        if datagram == b"\xff" or len(datagram) == 0:   # cflib's scan probe: any answer will do
            self.sock.sendto(b"\xff", address)
            return
        port, channel, payload = datagram[0] >> 4, datagram[0] & 0x3, datagram[1:]
        handler = {PORT_LINK: self.on_link, PORT_PLATFORM: self.on_platform, PORT_LOG: self.on_log,
                   PORT_PARAM: self.on_param, PORT_MEM: self.on_mem}.get(port)
        # Every request but an echo names its command in the first byte; the rest (the
        # commander's setpoints among them) a passive fake ignores.
        if handler is not None and (payload or port == PORT_LINK):
            handler(channel, payload)

    def on_link(self, channel, payload):
        if channel == 0:      # echo: cflib's latency pings
            self.send(PORT_LINK, 0, payload)
        elif channel == 1:    # source: the magic string tells cflib it may ask for a version
            self.send(PORT_LINK, 1, b"Bitcraze Crazyflie")

    def on_platform(self, channel, payload):
        if channel != 1:
            return
        if payload[0] == 0:   # protocol version
            self.send(PORT_PLATFORM, 1, bytes([0, self.options.protocol_version]))
        elif payload[0] == 1:  # firmware version string
            self.send(PORT_PLATFORM, 1, b"\x01nanotune-fake")

    def on_mem(self, channel, payload):
        if channel == 0 and payload[0] == 1:   # number of memories
            self.send(PORT_MEM, 0, bytes([1, 0]))

    def answer_toc(self, port, payload, entries, crc, encode_item):
        command = payload[0]
        if command == 1:      # info, V1
            self.send(port, 0, struct.pack("<BBIBB", 1, len(entries), crc, LOG_MAX_BLOCKS, 128))
        elif command == 3:    # info, V2
            self.send(port, 0, struct.pack("<BHIBB", 3, len(entries), crc, LOG_MAX_BLOCKS, 128))
        elif command == 0 and len(payload) >= 2 and payload[1] < len(entries):   # item, V1
            self.send(port, 0, bytes([0, payload[1]]) + encode_item(entries[payload[1]]))
        elif command == 2 and len(payload) >= 3:                                 # item, V2
            index = payload[1] | (payload[2] << 8)
            if index < len(entries):
                self.send(port, 0, bytes([2, payload[1], payload[2]]) + encode_item(entries[index]))

    def on_log(self, channel, payload):
        if channel == 0:
            self.answer_toc(PORT_LOG, payload, LOG_TOC, self.log_toc_crc,
                            lambda e: bytes([e[2]]) + encode_toc_name(e[0], e[1]))
        elif channel == 1:
            self.on_log_settings(payload)

    def on_log_settings(self, payload):
        command = payload[0]
        if command == 5:      # reset: every block goes
            self.blocks.clear()
            self.send(PORT_LOG, 1, bytes([5, 0, 0]))
            return
        if len(payload) < 2:
            return
        block_id = payload[1]
        status = 0
        if command in (0, 6):        # create (V1, V2)
            if block_id in self.blocks:
                status = errno.EEXIST
            elif len(self.blocks) >= LOG_MAX_BLOCKS:
                status = errno.ENOMEM
            else:
                block = LogBlock()
                status = self.append_variables(block, payload[2:], v2=command == 6)
                if status == 0:
                    self.blocks[block_id] = block
        elif command in (1, 7):      # append (V1, V2)
            block = self.blocks.get(block_id)
            status = errno.ENOENT if block is None else self.append_variables(block, payload[2:], v2=command == 7)
        elif command == 2:           # delete
            status = errno.ENOENT if self.blocks.pop(block_id, None) is None else 0
        elif command == 3:           # start; the period is in units of 10 ms
            block = self.blocks.get(block_id)
            if block is None or len(payload) < 3 or payload[2] == 0:
                status = errno.ENOENT if block is None else errno.EINVAL
            else:
                block.period_ms = 10 * payload[2]
                block.next_due = time.monotonic()
                if self.play_start_mono is None:
                    self.play_start_mono = block.next_due
                    self.announce_start()
        elif command == 4:           # stop
            block = self.blocks.get(block_id)
            if block is None:
                status = errno.ENOENT
            else:
                block.next_due = None
        else:
            status = errno.ENOEXEC
        self.send(PORT_LOG, 1, bytes([command, block_id, status]))

    def append_variables(self, block, data, v2):
        """Adds the (type byte, TOC id) pairs of a create / append; an errno or 0."""
        added = []
        step = 3 if v2 else 2
        if len(data) % step != 0:
            return errno.EINVAL
        for i in range(0, len(data), step):
            types = data[i]
            index = (data[i + 1] | (data[i + 2] << 8)) if v2 else data[i + 1]
            fetch = types & 0x0F
            if index >= len(LOG_TOC) or fetch not in LOG_TYPES:
                return errno.ENOENT
            added.append((index, fetch))
        candidate = block.variables + added
        if sum(struct.calcsize(LOG_TYPES[f]) for _, f in candidate) > LOG_MAX_BLOCK_BYTES:
            return errno.E2BIG
        block.variables = candidate
        return 0

    def on_param(self, channel, payload):
        if channel == 0:
            self.answer_toc(PORT_PARAM, payload, PARAM_TOC, self.param_toc_crc,
                            lambda e: bytes([e[2]]) + encode_toc_name(e[0], e[1]))
        elif channel in (1, 2):
            # Ids are 2 bytes from protocol 4 on, 1 byte before; a V2 read answers a status
            # byte before the value.
            id_size = 2 if self.options.protocol_version >= 4 else 1
            if len(payload) < id_size:
                return
            ident = payload[:id_size]
            index = int.from_bytes(ident, "little")
            if index >= len(PARAM_TOC):
                return
            if channel == 1:      # read
                status = b"\0" if id_size == 2 else b""
                self.send(PORT_PARAM, 1, ident + status + bytes([self.param_values[index]]))
            elif len(payload) > id_size and not PARAM_TOC[index][2] & 0x40:   # write: the new value back
                self.param_values[index] = payload[id_size]
                self.send(PORT_PARAM, 2, ident + bytes([payload[id_size]]))

    # Log data.
    def announce_start(self):
        """One JSON line on stdout: when the flight starts playing and when the tick was 0."""
        mono = self.play_start_mono
        print(json.dumps({"event": "playing", "start_utime": self.host_utime_of(mono),
                          "boot_utime": self.host_utime_of(self.boot_mono),
                          "flight_start_utime": self.flight.utimes[0],
                          "flight_end_utime": self.flight.utimes[-1]}), flush=True)

    def reboot_if_due(self, now):
        played = self.playing_for(now)
        o = self.options
        if self.rebooted or o.reboot_at is None or played is None or played < o.reboot_at:
            return
        # The firmware starts again: no blocks, and the tick counts from 0 when it is back.
        self.rebooted = True
        self.blocks.clear()
        self.outgoing.clear()
        self.boot_mono = now + o.reboot_downtime
        print(json.dumps({"event": "rebooted", "boot_utime": self.host_utime_of(self.boot_mono)}), flush=True)

    def value_of(self, index, sample):
        group, name, _ = LOG_TOC[index]
        full = group + "." + name
        if full in sample:
            return sample[full]
        return 3.9 if full == "pm.vbat" else 0.0

    def sample_blocks(self, now):
        for block_id, block in self.blocks.items():
            if block.next_due is not None and now - block.next_due > 1.0:
                block.next_due = now   # stopped for a second (SIGSTOP, a debugger): no burst of old samples
            while block.next_due is not None and block.next_due <= now:
                # A late wake-up sends what was due since, each with its own tick: the
                # firmware's timer does not skip, the loaded host only adds latency.
                due = block.next_due
                block.next_due = due + block.period_ms / 1000.0
                self.send_sample(block_id, block, due)

    def send_sample(self, block_id, block, due):
        played = self.playing_for(due)
        # Rounded, not truncated: a packet due exactly when a sample starts carries it.
        sample = self.flight.at(int(round(played * 1e6)))
        tick = self.tick_ms(due) & 0xFFFFFF
        data = bytearray([block_id, tick & 0xFF, (tick >> 8) & 0xFF, (tick >> 16) & 0xFF])
        for index, fetch in block.variables:
            value = self.value_of(index, sample)
            code = LOG_TYPES[fetch]
            data += struct.pack(code, value if code in ("<f", "<e") else int(round(value)))
        self.stats["log_packets"] += 1
        if self.link_down(due):
            self.stats["silenced"] += 1
            return
        if self.random.random() < self.options.loss:
            self.stats["lost"] += 1
            return
        # The latency counts from when the sample was due, not from this late wake-up.
        delay = due + self.random.uniform(0.0, self.options.jitter_ms / 1000.0) - time.monotonic()
        self.send(PORT_LOG, 2, data, delay_s=delay)

    def next_wakeup(self, now):
        times = [b.next_due for b in self.blocks.values() if b.next_due is not None]
        if self.outgoing:
            times.append(self.outgoing[0][0])
        return max(0.0, min(times) - now) if times else 0.05

    def finished(self, now):
        played = self.playing_for(now)
        return played is not None and played * 1e6 > self.flight.duration_us + self.options.linger_s * 1e6

    def run(self):
        while True:
            now = time.monotonic()
            if self.finished(now):
                break
            readable, _, _ = select.select([self.sock], [], [], min(self.next_wakeup(now), 0.05))
            if readable:
                try:
                    datagram, address = self.sock.recvfrom(1024)
                except OSError:   # an ICMP error of a client that went away: nothing to read
                    continue
                self.handle(datagram, address)
            now = time.monotonic()
            self.reboot_if_due(now)
            self.sample_blocks(now)
            self.flush(now)
        print(json.dumps({"event": "finished", **self.stats}), flush=True)


def parse_args(argv):
    parser = argparse.ArgumentParser(prog="nanotune bridge crazyflie-sim", description=__doc__.split("\n\n")[0])
    parser.add_argument("--flight", required=True, help="nanotune flight log (.lcmlog) whose odometry is played")
    parser.add_argument("--port", type=int, required=True, help="UDP port (the SITL build uses 19850+)")
    parser.add_argument("--host", default="127.0.0.1", help="address to listen on")
    parser.add_argument("--jitter-ms", type=float, default=0.0, help="log packets wait uniform [0, J] ms")
    parser.add_argument("--loss", type=float, default=0.0, help="probability that a log packet is lost")
    parser.add_argument("--drift-ppm", type=float, default=0.0, help="the drone's clock runs fast by this")
    parser.add_argument("--uptime-s", type=float, default=2.0, help="tick at start, s since boot")
    parser.add_argument("--reboot-at", type=float, help="reboot this many s into the flight")
    parser.add_argument("--reboot-downtime", type=float, default=1.0, help="s silent while rebooting")
    parser.add_argument("--link-loss-at", type=float, help="lose the link this many s into the flight")
    parser.add_argument("--link-loss-for", type=float, default=1.0, help="s without a link")
    parser.add_argument("--linger-s", type=float, default=0.5, help="s of the last sample after the flight ends")
    parser.add_argument("--seed", type=int, default=1, help="seed of jitter and loss")
    parser.add_argument("--protocol-version", type=int, default=PROTOCOL_VERSION,
                        help="CRTP protocol version answered (below 4: cflib uses the V1 TOC and log commands)")
    options = parser.parse_args(argv)
    if not 0.0 <= options.loss < 1.0:
        parser.error("--loss %g: must be in [0, 1)" % options.loss)
    if options.jitter_ms < 0 or options.uptime_s < 0:
        parser.error("--jitter-ms and --uptime-s must be >= 0")
    if not 0 < options.port < 65536:
        parser.error("--port %d: not a UDP port" % options.port)
    return options


def main(argv=None):
    options = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        flight = Flight(flight_log.read_odometry(options.flight))
    except (OSError, ValueError) as error:
        print("crazyflie-sim: %s" % error, file=sys.stderr)
        return 2
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    try:
        sock.bind((options.host, options.port))
    except OSError as error:
        print("crazyflie-sim: cannot listen on udp://%s:%d: %s" % (options.host, options.port, error), file=sys.stderr)
        return 2
    print("crazyflie-sim: udp://%s:%d plays %d odometry samples (%.1f s) of %s" % (
        options.host, options.port, len(flight.utimes), flight.duration_us / 1e6, options.flight), file=sys.stderr)
    try:
        FakeCrazyflie(flight, sock, options).run()
    except KeyboardInterrupt:
        pass
    return 0


if __name__ == "__main__":
    sys.exit(main())
