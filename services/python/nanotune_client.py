#!/usr/bin/env python3
"""A minimal nanotune daemon client: prints the poses and sends one signed command.

Needs the Python `lcm` module (pip install lcm; Debian does not package it) and the
generated bindings (pure Python, no `lcm` needed to sign):
    PYTHONPATH=build/lcm_types/lcm_gen/python python3 services/python/nanotune_client.py \
        --lcm tcpq://127.0.0.1:7700 --key-file key status

The signature is what services/command_auth.h checks: HMAC-SHA256, under the key
file's bytes (trailing whitespace removed), of the command's own LCM encoding with an
empty tag (tag_size = 0); a fresh nonce and the send time make it single-use. The
daemon's answer (daemon_answer_t on NANOTUNE_ANSWER) is signed the same way: only an
answer to our own nonce whose tag verifies is taken (verified_answer).
"""
import argparse
import hashlib
import hmac
import json
import os
import secrets
import time

from nanotune_msgs import daemon_answer_t, daemon_command_t, pose_estimate_t


def signed_command(name, args, key):
    """A daemon_command_t for `name` with JSON `args`, signed under `key` (bytes; None:
    unsigned, for a daemon started with --insecure-commands). Tested against the
    daemon's verifier by test/services/python_client_test.cc."""
    command = daemon_command_t()
    command.utime = int(time.time() * 1e6)
    command.nonce = secrets.token_hex(16)
    command.command = name
    command.args_json = json.dumps(args)
    command.tag_size = 0
    command.tag = b""
    if key is not None:
        command.tag = hmac.new(key, command.encode(), hashlib.sha256).digest()
        command.tag_size = len(command.tag)
    return command


def verified_answer(data, nonce, key):
    """The daemon_answer_t in `data` when it answers the command with `nonce` and its tag
    verifies under `key` (None: only an unsigned answer, from an --insecure-commands
    daemon); else None. Tested against the daemon's signer by
    test/services/python_client_test.cc."""
    try:
        answer = daemon_answer_t.decode(data)
    except Exception:  # not an answer at all
        return None
    if answer.nonce != nonce:
        return None
    tag = bytes(answer.tag)
    if key is None:
        return answer if answer.tag_size == 0 else None
    if answer.tag_size == 0:
        return None
    answer.tag_size = 0
    answer.tag = b""
    expected = hmac.new(key, answer.encode(), hashlib.sha256).digest()
    answer.tag_size = len(tag)
    answer.tag = tag
    return answer if hmac.compare_digest(tag, expected) else None


def main():
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--lcm", required=True)
    parser.add_argument("--key-file", help="the daemon's key (mode 600); omit for --insecure-commands daemons")
    parser.add_argument("command", nargs="?", default="status")
    parser.add_argument("--args", default="{}")
    parser.add_argument("--poses", type=int, default=5, help="poses to print before sending")
    parser.add_argument("--timeout", type=float, default=10.0)
    options = parser.parse_args()
    key = None
    if options.key_file:
        if os.stat(options.key_file).st_mode & 0o077:
            raise SystemExit(f"{options.key_file} must be readable by its owner only (chmod 600)")
        key = open(options.key_file, "rb").read().rstrip()

    try:
        import lcm  # only the transport needs it
    except ImportError:
        raise SystemExit("nanotune_client: the Python lcm module is missing (pip install lcm)")
    bus = lcm.LCM(options.lcm)
    seen = []
    bus.subscribe("NANOTUNE_POSE", lambda _, data: seen.append(pose_estimate_t.decode(data)))
    deadline = time.time() + options.timeout
    while len(seen) < options.poses and time.time() < deadline:
        bus.handle_timeout(100)
    for p in seen:
        print(f"pose utime {p.utime} x {p.x:.3f} y {p.y:.3f} z {p.z:.3f} phi {p.phi:.3f} "
              f"model {p.model_id} latency {p.latency_us} us")

    command = signed_command(options.command, json.loads(options.args), key)
    answer = {}

    def on_answer(_, data):
        verified = verified_answer(data, command.nonce, key)
        if verified is None or "state" in answer:
            return
        print(f"{verified.state}: {verified.message}")
        if verified.state != "accepted":
            answer["state"] = verified.state

    bus.subscribe("NANOTUNE_ANSWER", on_answer)
    bus.publish("NANOTUNE_COMMAND", command.encode())
    deadline = time.time() + options.timeout
    while "state" not in answer and time.time() < deadline:
        bus.handle_timeout(100)
    raise SystemExit(0 if answer.get("state") == "done" else 1)


if __name__ == "__main__":
    main()
