"""The Crazyflie's state estimate through Bitcraze's cflib, one line per sample on stdout.

`nanotune bridge crazyflie` runs this with $NANOTUNE_PYTHON and reads its stdout; it
maps the tick onto host time, checks the values and publishes odometry_t (C++,
services/crazyflie_odometry.h). The lines (space-separated, floats as Python repr):

    S tick_ms receive_us x y z yaw_deg vx vy vz   a log packet (tick: 24-bit ms since boot)
    C uri                                         connected and logging
    L reason                                      link lost (reconnecting)
    F reason                                      a connection attempt failed (retrying)
    X reason                                      a fatal error (bad variable, bad URI); exits 2

One log block holds the pose as float (16 bytes) and the velocities as FP16 (6 bytes):
all seven floats (28 bytes) would not fit the 26 a log packet carries, and one block
means one tick per sample. Reconnects with exponential back-off after a link loss,
a failed attempt, or no log data for --watchdog-s (the UDP driver reports no loss).
"""
import argparse
import logging
import sys
import threading
import time

DEFAULT_VARIABLES = ("stateEstimate.x,stateEstimate.y,stateEstimate.z,stateEstimate.yaw,"
                     "stateEstimate.vx,stateEstimate.vy,stateEstimate.vz")
_print_lock = threading.Lock()


def emit(*fields):
    with _print_lock:
        sys.stdout.write(" ".join(str(f) for f in fields) + "\n")
        sys.stdout.flush()


def parse_args(argv):
    parser = argparse.ArgumentParser(prog="nanotune_crazyflie.link")
    parser.add_argument("--uri", required=True, help="cflib URI: radio://0/80/2M/E7E7E7E7E7, usb://0, udp://H:P, ...")
    parser.add_argument("--variables", default=DEFAULT_VARIABLES,
                        help="x, y, z (m), yaw (deg), vx, vy, vz (m/s) log variables, comma-separated")
    parser.add_argument("--period-ms", type=int, default=10, help="log period, ms (multiple of 10)")
    parser.add_argument("--connect-timeout-s", type=float, default=1.0)
    parser.add_argument("--watchdog-s", type=float, default=0.5, help="no log data this long = link lost")
    parser.add_argument("--backoff-min-s", type=float, default=0.1)
    parser.add_argument("--backoff-max-s", type=float, default=2.0)
    options = parser.parse_args(argv)
    options.variables = [v.strip() for v in options.variables.split(",")]
    if len(options.variables) != 7 or any("." not in v for v in options.variables):
        parser.error("--variables: seven group.name log variables, got %r" % ",".join(options.variables))
    if options.period_ms < 10 or options.period_ms % 10 or options.period_ms > 2540:
        parser.error("--period-ms %d: a multiple of 10 in [10, 2540]" % options.period_ms)
    return options


class Session:
    """One connection: open, set the log block up, deliver samples until the link goes."""

    def __init__(self, cflib_modules, options):
        Crazyflie, self.LogConfig = cflib_modules
        self.options = options
        self.cf = Crazyflie(rw_cache=None)
        # An observer never commands: close_link() sends a zero setpoint first, which would
        # stop the motors of a drone that another client is flying.
        self.cf.commander.send_setpoint = lambda *args, **kwargs: None
        self.connected = threading.Event()
        self.ended = threading.Event()
        self.reason = ""
        self.last_data = None
        self.announced = False
        self.cf.connected.add_callback(lambda uri: self.connected.set())
        self.cf.connection_failed.add_callback(lambda uri, message: self.end(message))
        self.cf.connection_lost.add_callback(lambda uri, message: self.end(message))

    def end(self, reason):
        # cflib's message may carry a traceback: its first line says enough.
        self.reason = " ".join(str(reason).split("Traceback")[0].split()) or "link closed"
        self.ended.set()

    def on_data(self, tick, data, _block):
        receive_us = time.time_ns() // 1000
        self.last_data = time.monotonic()
        values = [data[name] for name in self.options.variables]
        emit("S", tick, receive_us, *(repr(float(v)) for v in values))

    def start_logging(self):
        block = self.LogConfig(name="nanotune_odometry", period_in_ms=self.options.period_ms)
        for i, name in enumerate(self.options.variables):
            block.add_variable(name, "float" if i < 4 else "FP16")
        try:
            self.cf.log.add_config(block)
        except KeyError as error:
            emit("X", "%s: the drone's log TOC lacks it (see --variables)" % (error.args[0] if error.args else error))
            return False
        block.data_received_cb.add_callback(self.on_data)
        block.error_cb.add_callback(lambda _b, message: self.end("log block refused: %s" % message))
        block.start()
        return True

    def run(self):
        """Returns (ever_logged, fatal)."""
        self.cf.open_link(self.options.uri)
        if self.ended.is_set() and self.cf.link is None and "URI" in self.reason:
            emit("X", "--uri %s: %s" % (self.options.uri, self.reason))   # no driver takes it: retrying cannot help
            return False, True
        if not self.connected.wait(self.options.connect_timeout_s) or self.ended.is_set():
            emit("F", self.reason or "no answer in %.1f s" % self.options.connect_timeout_s)
            return False, False
        if not self.start_logging():
            return False, True
        started = time.monotonic()
        while not self.ended.wait(0.05):
            reference = self.last_data if self.last_data is not None else started
            if time.monotonic() - reference > self.options.watchdog_s + (0 if self.last_data else 1.0):
                self.reason = "no log data for %.1f s" % self.options.watchdog_s
                break
            if self.last_data is not None and not self.announced:
                self.announced = True
                emit("C", self.options.uri)
        emit("L", self.reason)
        return self.last_data is not None, False

    def close(self):
        try:
            self.cf.close_link()
        except Exception:   # a link that is already gone may fail to close; nothing to keep
            pass


def main(argv=None):
    options = parse_args(sys.argv[1:] if argv is None else argv)
    try:
        import cflib.crtp
        from cflib.crazyflie import Crazyflie
        from cflib.crazyflie.log import LogConfig
    except ImportError:
        print("nanotune bridge crazyflie: %s has no cflib; install it with `%s -m pip install cflib` "
              "or set NANOTUNE_PYTHON to a Python that has it" % (sys.executable, sys.executable), file=sys.stderr)
        return 3
    # cflib warns on stderr about what the lines above report (lost links, packets of a
    # block the last session made); errors still come through.
    logging.getLogger("cflib").setLevel(logging.ERROR)
    cflib.crtp.init_drivers()
    backoff = options.backoff_min_s
    try:
        while True:
            session = Session((Crazyflie, LogConfig), options)
            try:
                logged, fatal = session.run()
            finally:
                # Closing joins cflib's receive threads (up to their 1 s timeouts): done
                # aside, so that the next attempt does not wait for it.
                threading.Thread(target=session.close, daemon=True).start()
            if fatal:
                return 2
            backoff = options.backoff_min_s if logged else min(2 * backoff, options.backoff_max_s)
            time.sleep(backoff)
    except KeyboardInterrupt:
        return 0


if __name__ == "__main__":
    sys.exit(main())
