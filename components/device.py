"""The UDP datagram format between the co-simulation and a haptic device (or its emulator).

One datagram per communication step and direction, little-endian:

    offset  size  field
    0       4     magic b"HSID"
    4       2     version (uint16, VERSION)
    6       2     kind (uint16): TORQUE (host -> device) or STATE (device -> host)
    8       4     sequence number (uint32): the host's step count; a STATE answers the TORQUE of that number
    12      8     time stamp (float64, s): TORQUE, the step's start t_k; STATE, the time of the state, t_k + h
    20      2     count of the values that follow (uint16)
    22      8 n   values (float64): TORQUE, u_l[1..3] (N.m) and the step h (s);
                  STATE, q_l[1..3] (rad) and dq_l[1..3] (rad/s)

A datagram of another magic, version, kind or size is refused (DatagramError
names why) and counted; the receiver keeps the newest datagram by sequence
number, counting older ones that arrive after it as out of order.
"""
from __future__ import annotations

import socket
import struct
from dataclasses import dataclass

MAGIC = b"HSID"
VERSION = 1
TORQUE, STATE = 1, 2
COUNTS = {TORQUE: 4, STATE: 6}
_HEADER = struct.Struct("<4sHHIdH")


class DatagramError(ValueError):
    """A datagram that does not follow the format; the message says how."""


@dataclass(frozen=True)
class Datagram:
    kind: int
    seq: int
    time: float
    values: tuple[float, ...]


def encode(kind: int, seq: int, time: float, values: list[float] | tuple[float, ...]) -> bytes:
    if len(values) != COUNTS[kind]:
        raise DatagramError(f"kind {kind} carries {COUNTS[kind]} values, got {len(values)}")
    return _HEADER.pack(MAGIC, VERSION, kind, seq & 0xFFFFFFFF, time, len(values)) + struct.pack(
        f"<{len(values)}d", *values)


def decode(data: bytes, kind: int) -> Datagram:
    """The datagram of the expected kind in ``data``; DatagramError if it is not one."""
    if len(data) < _HEADER.size:
        raise DatagramError(f"short datagram: {len(data)} bytes, the header alone has {_HEADER.size}")
    magic, version, got_kind, seq, time, count = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise DatagramError(f"not an hsi-cosim datagram (magic {magic!r})")
    if version != VERSION:
        raise DatagramError(f"version {version}, expected {VERSION}")
    if got_kind != kind:
        raise DatagramError(f"kind {got_kind}, expected {kind}")
    if count != COUNTS[kind] or len(data) != _HEADER.size + 8 * count:
        raise DatagramError(f"size {len(data)} bytes with {count} values; kind {kind} has {COUNTS[kind]} values, "
                            f"{_HEADER.size + 8 * COUNTS[kind]} bytes")
    return Datagram(kind, seq, time, struct.unpack_from(f"<{count}d", data, _HEADER.size))


class Receiver:
    """The newest datagram of one kind received on a UDP socket, with counts of what was refused or late."""

    def __init__(self, sock: socket.socket, kind: int) -> None:
        self.sock, self.kind = sock, kind
        self.newest: Datagram | None = None
        self.received = self.bad = self.out_of_order = 0
        self.last_error = ""

    def drain(self) -> None:
        """Take every datagram waiting on the socket (non-blocking)."""
        while True:
            try:
                data = self.sock.recv(65536, socket.MSG_DONTWAIT)
            except (BlockingIOError, InterruptedError):
                return
            self.take(data)

    def take(self, data: bytes) -> None:
        try:
            d = decode(data, self.kind)
        except DatagramError as exc:
            self.bad += 1
            self.last_error = str(exc)
            return
        self.received += 1
        if self.newest is not None and d.seq <= self.newest.seq:
            self.out_of_order += 1
            return
        self.newest = d
