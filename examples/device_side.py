"""The device's side of the hsi-cosim device link, with nothing but Python's standard library.

Copy this file to the machine of a real haptic device and fill in ``read_state`` and ``apply_torque`` with
its vendor SDK's calls; the co-simulation's DeviceBridge is the other side (format: components/device.py,
docs/fmus.md "The device link"). Run it with the key both sides share:

    HSI_COSIM_DEVICE_KEY=<hex> python device_side.py --host <the co-simulation's address> [--port 47810]

It answers only the host it is given, only datagrams with the key's MAC, saturates each torque at U_MAX,
and applies zero torque when no valid TORQUE has come for TIMEOUT seconds or the host ends its run (h = 0).
"""
from __future__ import annotations

import argparse
import hashlib
import hmac
import os
import socket
import struct
import time

HEADER = struct.Struct("<4sHHIdH")  # magic, version 2, kind, sequence number, time stamp, count
TORQUE, STATE, MAC_SIZE = 1, 2, 16
U_MAX = (0.88, 0.44, 0.44)  # N.m: the Phantom Omni's peak force (3.3 N) through its Jacobian
TIMEOUT = 0.1  # s without a valid TORQUE before the device goes limp


def mac(key: bytes, body: bytes) -> bytes:
    return hashlib.blake2b(body, digest_size=MAC_SIZE, key=key).digest()


def read_state() -> list[float]:
    """The device's joint angles q_l[1..3] (rad) and velocities dq_l[1..3] (rad/s): the vendor SDK's call."""
    return [0.0] * 6


def apply_torque(u: list[float]) -> None:
    """Command the joint torques u (N.m) through the vendor SDK."""


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--host", required=True, help="the co-simulation's address: the only sender answered")
    p.add_argument("--port", type=int, default=47810)
    args = p.parse_args()
    key = bytes.fromhex(os.environ["HSI_COSIM_DEVICE_KEY"])
    host = socket.gethostbyname(args.host)
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("", args.port))
    sock.settimeout(TIMEOUT)
    while True:
        try:
            data, sender = sock.recvfrom(1024)
        except TimeoutError:
            apply_torque([0.0, 0.0, 0.0])  # the watchdog: no host, no force
            continue
        if sender[0] != host or len(data) != HEADER.size + 32 + MAC_SIZE:
            continue
        body, tag = data[:-MAC_SIZE], data[-MAC_SIZE:]
        magic, version, kind, seq, t, count = HEADER.unpack_from(body)
        if not hmac.compare_digest(tag, mac(key, body)) or (magic, version, kind, count) != (b"HSID", 2, TORQUE, 4):
            continue
        *u, h = struct.unpack_from("<4d", body, HEADER.size)
        if h == 0.0:  # the host's run has ended
            apply_torque([0.0, 0.0, 0.0])
            continue
        apply_torque([max(-m, min(m, x)) if x == x else 0.0 for x, m in zip(u, U_MAX)])
        time.sleep(max(0.0, min(h, 0.01)))  # the device moves for the step (its servo loop runs meanwhile)
        reply = HEADER.pack(b"HSID", 2, STATE, seq, t + h, 6) + struct.pack("<6d", *read_state())
        sock.sendto(reply + mac(key, reply), sender)


if __name__ == "__main__":
    main()
