"""The UDP link between the co-simulation and a haptic device (or its emulator): datagrams, key, endpoint.

One datagram per communication step and direction, little-endian (format version 2):

    offset     size  field
    0          4     magic b"HSID"
    4          2     version (uint16, VERSION = 2)
    6          2     kind (uint16): TORQUE (host -> device) or STATE (device -> host)
    8          4     sequence number (uint32): the host's step count; a STATE answers the TORQUE of that number
    12         8     time stamp (float64, s): TORQUE, the step's start t_k; STATE, the time of the state, t_k + h
    20         2     count n of the values that follow (uint16)
    22         8 n   values (float64): TORQUE, u_l[1..3] (N.m) and the step h (s), h = 0 ending the run
                     (no reply; the device releases the host and applies zero torque);
                     STATE, q_l[1..3] (rad) and dq_l[1..3] (rad/s)
    22 + 8 n   16    MAC: keyed BLAKE2b (digest size 16) of bytes 0 .. 22 + 8 n - 1, with the shared key

The key (16 to 64 bytes, written as hex) is shared by host and device through a key file or the environment
variable HSI_COSIM_DEVICE_KEY, never through a scenario, a command line, results or logs. Without a key the
MAC is the unkeyed BLAKE2b digest: a checksum, allowed on loopback only. A datagram of another magic,
version, kind, size or MAC is refused (DatagramError names why); an :class:`Endpoint` also refuses, by
reason, every datagram that does not come from its peer.
"""
from __future__ import annotations

import hashlib
import hmac
import ipaddress
import os
import socket
import struct
from collections.abc import Iterator
from dataclasses import dataclass
from pathlib import Path

MAGIC = b"HSID"
VERSION = 2
TORQUE, STATE = 1, 2
COUNTS = {TORQUE: 4, STATE: 6}
MAC_SIZE = 16
KEY_VARIABLE = "HSI_COSIM_DEVICE_KEY"
DEFAULT_PORT = 47810
_HEADER = struct.Struct("<4sHHIdH")
# Why an Endpoint refused a datagram: its format, its MAC, or its sender.
REFUSALS = ("format", "forged", "foreign")


class DatagramError(ValueError):
    """A datagram refused; ``reason`` is one of REFUSALS, the message says how."""

    def __init__(self, message: str, reason: str = "format") -> None:
        super().__init__(message)
        self.reason = reason


@dataclass(frozen=True)
class Datagram:
    kind: int
    seq: int
    time: float
    values: tuple[float, ...]


def _mac(key: bytes | None, data: bytes) -> bytes:
    return hashlib.blake2b(data, digest_size=MAC_SIZE, key=key or b"").digest()


def size(kind: int) -> int:
    """Bytes of a datagram of this kind."""
    return _HEADER.size + 8 * COUNTS[kind] + MAC_SIZE


def encode(kind: int, seq: int, time: float, values: list[float] | tuple[float, ...],
           key: bytes | None = None) -> bytes:
    if len(values) != COUNTS[kind]:
        raise DatagramError(f"kind {kind} carries {COUNTS[kind]} values, got {len(values)}")
    body = _HEADER.pack(MAGIC, VERSION, kind, seq & 0xFFFFFFFF, time, len(values)) + struct.pack(
        f"<{len(values)}d", *values)
    return body + _mac(key, body)


def decode(data: bytes, kind: int, key: bytes | None = None) -> Datagram:
    """The datagram of the expected kind in ``data``, its MAC checked; DatagramError if it is not one."""
    if len(data) < _HEADER.size:
        raise DatagramError(f"short datagram: {len(data)} bytes, the header alone has {_HEADER.size}")
    magic, version, got_kind, seq, time, count = _HEADER.unpack_from(data)
    if magic != MAGIC:
        raise DatagramError(f"not an hsi-cosim datagram (magic {magic!r})")
    if version != VERSION:
        raise DatagramError(f"version {version}, expected {VERSION}")
    if got_kind != kind:
        raise DatagramError(f"kind {got_kind}, expected {kind}")
    if count != COUNTS[kind] or len(data) != size(kind):
        raise DatagramError(f"size {len(data)} bytes with {count} values; kind {kind} has {COUNTS[kind]} values, "
                            f"{size(kind)} bytes")
    body = data[:-MAC_SIZE]
    if not hmac.compare_digest(data[-MAC_SIZE:], _mac(key, body)):
        raise DatagramError("MAC does not match: another key, no key, or altered", "forged")
    return Datagram(kind, seq, time, struct.unpack_from(f"<{count}d", data, _HEADER.size))


def load_key(key_file: str = "") -> bytes | None:
    """The shared key: the hex text of ``key_file``, else of $HSI_COSIM_DEVICE_KEY; None when neither is given.

    Raises ValueError naming the source (never the key) for a key that is not 16 to 64 bytes of hex.
    """
    if key_file:
        try:
            text, source = Path(key_file).read_text().strip(), f"key file {key_file}"
        except OSError as exc:
            raise ValueError(f"cannot read the key file {key_file}: {exc.strerror}") from None
    elif os.environ.get(KEY_VARIABLE):
        text, source = os.environ[KEY_VARIABLE].strip(), f"${KEY_VARIABLE}"
    else:
        return None
    try:
        key = bytes.fromhex(text)
    except ValueError:
        raise ValueError(f"{source}: expected the key as hex digits") from None
    if not 16 <= len(key) <= 64:
        raise ValueError(f"{source}: the key has {len(key)} bytes, expected 16 to 64")
    return key


def resolve(host: str, port: int) -> tuple[str, int]:
    """(IPv4 address, port); ValueError for a port outside 1..65535 or a host that does not resolve."""
    if not 1 <= port <= 65535:
        raise ValueError(f"port {port} is outside 1..65535")
    try:
        return socket.gethostbyname(host), port
    except OSError as exc:
        raise ValueError(f"cannot resolve {host!r}: {exc}") from None


def is_loopback(address: str) -> bool:
    return ipaddress.ip_address(address).is_loopback


def facing_address(peer: tuple[str, int]) -> str:
    """The local address from which this machine reaches ``peer`` (no datagram is sent)."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as probe:
        probe.connect(peer)
        return probe.getsockname()[0]


class Endpoint:
    """One end of the link: a UDP socket bound to one local address, taking datagrams of one kind from its peer.

    ``peer`` None accepts any sender until :meth:`pin` names one. Every datagram refused is counted in
    ``refused`` by reason (REFUSALS); ``last_error`` says why the last one was.
    """

    def __init__(self, local: tuple[str, int], peer: tuple[str, int] | None, kind: int, key: bytes | None) -> None:
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        try:  # room for a burst of junk between two drains (the system may grant less)
            self.sock.setsockopt(socket.SOL_SOCKET, socket.SO_RCVBUF, 1 << 20)
            self.sock.bind(local)
        except OSError:
            self.sock.close()
            raise
        self.peer, self.kind, self.key = peer, kind, key
        self.refused = dict.fromkeys(REFUSALS, 0)
        self._last: tuple[str, object] = ("", "")

    @property
    def port(self) -> int:
        return self.sock.getsockname()[1]

    def pin(self, peer: tuple[str, int]) -> None:
        self.peer = peer

    def send(self, kind: int, seq: int, time: float, values: list[float] | tuple[float, ...]) -> None:
        self.sock.sendto(encode(kind, seq, time, values, self.key), self.peer)

    def refuse(self, reason: str, detail: object) -> None:
        """Count a datagram refused; ``detail`` (a message, or the sender) is kept for last_error."""
        self.refused[reason] += 1
        self._last = (reason, detail)

    @property
    def last_error(self) -> str:
        """Why the last datagram was refused (formatted only when asked: a burst of junk costs no text)."""
        reason, detail = self._last
        if reason == "foreign":
            return f"a datagram from {detail[0]}:{detail[1]}, not the peer"
        return str(detail)

    def receive(self) -> Iterator[tuple[Datagram, tuple[str, int]]]:
        """Every datagram waiting on the socket that decodes with the key, with its sender (non-blocking).

        A pinned endpoint refuses datagrams from anyone but its peer before looking at them."""
        while True:
            try:
                data, sender = self.sock.recvfrom(65536, socket.MSG_DONTWAIT)
            except (BlockingIOError, InterruptedError):
                return
            except OSError:  # e.g. an ICMP port-unreachable from an earlier send
                continue
            if self.peer is not None and sender != self.peer:
                self.refuse("foreign", sender)
                continue
            try:
                d = decode(data, self.kind, self.key)
            except DatagramError as exc:
                self.refuse(exc.reason, str(exc))
                continue
            yield d, sender

    def close(self) -> None:
        self.sock.close()
