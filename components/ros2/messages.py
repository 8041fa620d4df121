"""The ROS 2 messages the bridges speak, from their .msg definitions, and their CDR encoding (docs/ros2.md).

A ROS 2 node sees a message type ``pkg/msg/Type`` on DDS as ``pkg::msg::dds_::Type_``, encoded as plain
(XCDR1) little-endian CDR behind the 4-byte encapsulation header 00 01 00 00: primitives aligned to their
size (at most 8) from the start of the payload, a string as uint32 length (with its NUL), its bytes and a
NUL, a fixed array as its elements, an unbounded sequence as uint32 count and its elements (aligned only
when there is one). Each message here is its definition (``DEFINITIONS``: the fields of the .msg files of
builtin_interfaces, std_msgs, geometry_msgs, nav_msgs, sensor_msgs, rosgraph_msgs and the haptic drivers'
omni_msgs) and a :class:`Codec` made from it: the message flattened to its leaves
("pose.pose.position.x"; a sequence is one leaf, its value a list), runs of fixed-size leaves packed by
one precompiled ``struct`` per alignment, strings and sequences between them. That costs a
few microseconds a message where a generic serializer walks the tree in Python (tests/test_ros2.py
checks every byte against rosbags, an independent implementation).
"""
from __future__ import annotations

import hashlib
import json
import struct
from collections.abc import Sequence
from dataclasses import dataclass

# (field, type): a primitive, "string", (primitive, n) for a fixed array, (primitive or "string", None) for an
# unbounded sequence, or another message of this table
DEFINITIONS: dict[str, tuple[tuple[str, object], ...]] = {
    "builtin_interfaces/msg/Time": (("sec", "int32"), ("nanosec", "uint32")),
    "std_msgs/msg/Header": (("stamp", "builtin_interfaces/msg/Time"), ("frame_id", "string")),
    "geometry_msgs/msg/Vector3": (("x", "float64"), ("y", "float64"), ("z", "float64")),
    "geometry_msgs/msg/Point": (("x", "float64"), ("y", "float64"), ("z", "float64")),
    "geometry_msgs/msg/Quaternion": (("x", "float64"), ("y", "float64"), ("z", "float64"), ("w", "float64")),
    "geometry_msgs/msg/Pose": (("position", "geometry_msgs/msg/Point"),
                               ("orientation", "geometry_msgs/msg/Quaternion")),
    "geometry_msgs/msg/PoseStamped": (("header", "std_msgs/msg/Header"), ("pose", "geometry_msgs/msg/Pose")),
    "geometry_msgs/msg/PoseWithCovariance": (("pose", "geometry_msgs/msg/Pose"), ("covariance", ("float64", 36))),
    "geometry_msgs/msg/Twist": (("linear", "geometry_msgs/msg/Vector3"), ("angular", "geometry_msgs/msg/Vector3")),
    "geometry_msgs/msg/TwistStamped": (("header", "std_msgs/msg/Header"), ("twist", "geometry_msgs/msg/Twist")),
    "geometry_msgs/msg/TwistWithCovariance": (("twist", "geometry_msgs/msg/Twist"),
                                              ("covariance", ("float64", 36))),
    "geometry_msgs/msg/Wrench": (("force", "geometry_msgs/msg/Vector3"), ("torque", "geometry_msgs/msg/Vector3")),
    "geometry_msgs/msg/WrenchStamped": (("header", "std_msgs/msg/Header"), ("wrench", "geometry_msgs/msg/Wrench")),
    "nav_msgs/msg/Odometry": (("header", "std_msgs/msg/Header"), ("child_frame_id", "string"),
                              ("pose", "geometry_msgs/msg/PoseWithCovariance"),
                              ("twist", "geometry_msgs/msg/TwistWithCovariance")),
    "rosgraph_msgs/msg/Clock": (("clock", "builtin_interfaces/msg/Time"),),
    "sensor_msgs/msg/JointState": (("header", "std_msgs/msg/Header"), ("name", ("string", None)),
                                   ("position", ("float64", None)), ("velocity", ("float64", None)),
                                   ("effort", ("float64", None))),
    # the Phantom Omni / Geomagic Touch drivers' force command (omni_msgs/msg/OmniFeedback.msg)
    "omni_msgs/msg/OmniFeedback": (("force", "geometry_msgs/msg/Vector3"),
                                   ("position", "geometry_msgs/msg/Vector3")),
}
PRIMITIVES = {"int32": "i", "uint32": "I", "float64": "d", "float32": "f", "int64": "q", "uint64": "Q",
              "uint8": "B", "int8": "b", "bool": "?", "int16": "h", "uint16": "H"}
HEADER = b"\x00\x01\x00\x00"  # CDR_LE encapsulation, no options


# type_description_interfaces/msg/FieldType: the ids of REP 2011's type descriptions (a fixed array adds 48, an
# unbounded sequence 144)
FIELD_TYPE_IDS = {"int8": 2, "uint8": 3, "int16": 4, "uint16": 5, "int32": 6, "uint32": 7, "int64": 8, "uint64": 9,
                  "float32": 10, "float64": 11, "bool": 15, "string": 17}
NESTED, ARRAY, SEQUENCE = 1, 48, 144
SEQUENCE_OF = "[]"  # a sequence leaf's kind: its element's kind and this, e.g. "float64[]"


def _description(ros_type: str) -> dict:
    fields = []
    for name, kind in DEFINITIONS[ros_type]:
        capacity, nested = 0, ""
        if isinstance(kind, tuple) and kind[1] is None:
            tid = FIELD_TYPE_IDS[kind[0]] + SEQUENCE
        elif isinstance(kind, tuple):
            tid, capacity = FIELD_TYPE_IDS[kind[0]] + ARRAY, kind[1]
        elif kind in DEFINITIONS:
            tid, nested = NESTED, str(kind)
        else:
            tid = FIELD_TYPE_IDS[str(kind)]
        fields.append({"name": name, "type": {"type_id": tid, "capacity": capacity, "string_capacity": 0,
                                              "nested_type_name": nested}})
    return {"type_name": ros_type, "fields": fields}


def _referenced(ros_type: str) -> set[str]:
    out: set[str] = set()
    for _, kind in DEFINITIONS[ros_type]:
        if isinstance(kind, str) and kind in DEFINITIONS:
            out |= {kind} | _referenced(kind)
    return out


def type_hash(ros_type: str) -> str:
    """The RIHS01 type hash of a message (REP 2011: SHA-256 of its type description and those it refers to, as
    JSON), which ROS 2 from Iron announces in each endpoint's USER_DATA ("typehash=RIHS01_...;")."""
    doc = {"type_description": _description(ros_type),
           "referenced_type_descriptions": [_description(n) for n in sorted(_referenced(ros_type))]}
    return "RIHS01_" + hashlib.sha256(json.dumps(doc, separators=(", ", ": ")).encode()).hexdigest()


def dds_name(ros_type: str) -> str:
    """The DDS type name of a ROS 2 message: geometry_msgs/msg/Wrench -> geometry_msgs::msg::dds_::Wrench_."""
    pkg, kind, name = ros_type.split("/")
    return f"{pkg}::{kind}::dds_::{name}_"


def leaves(ros_type: str, prefix: str = "") -> list[tuple[str, str]]:
    """The message's primitive, string and sequence fields in wire order, as (dotted path, primitive, "string" or
    a sequence's element kind + "[]")."""
    out: list[tuple[str, str]] = []
    for name, kind in DEFINITIONS[ros_type]:
        path = f"{prefix}{name}"
        if isinstance(kind, tuple) and kind[1] is None:
            out.append((path, kind[0] + SEQUENCE_OF))
        elif isinstance(kind, tuple):
            out += [(f"{path}[{k}]", kind[0]) for k in range(kind[1])]
        elif kind in DEFINITIONS:
            out += leaves(kind, f"{path}.")
        else:
            out.append((path, kind))
    return out


@dataclass(frozen=True)
class _Run:
    """Consecutive fixed-size leaves: for each start residue (offset mod 8), their struct and each leaf's offset
    from the run's start; and the first leaf's index and alignment."""
    first: int  # index of its first leaf
    count: int
    align: int
    packers: dict[int, struct.Struct]
    offsets: dict[int, tuple[int, ...]]


def _run(kinds: Sequence[str], first: int) -> _Run:
    align = struct.calcsize(PRIMITIVES[kinds[0]])
    packers, offsets = {}, {}
    for residue in range(0, 8, align):
        fmt, pos, at = "<", residue, []
        for kind in kinds:
            size = struct.calcsize(PRIMITIVES[kind])
            pad = -pos % min(size, 8)
            fmt += "x" * pad + PRIMITIVES[kind]
            at.append(pos + pad - residue)
            pos += pad + size
        packers[residue], offsets[residue] = struct.Struct(fmt), tuple(at)
    return _Run(first, len(kinds), align, packers, offsets)


def _variable(kind: str) -> bool:
    """Whether a leaf's size depends on its value: a string or a sequence."""
    return kind == "string" or kind.endswith(SEQUENCE_OF)


def _put_string(out: bytearray, pos: int, text: str) -> int:
    raw = text.encode() + b"\x00"
    pad = -pos % 4
    out += b"\x00" * pad + struct.pack("<I", len(raw)) + raw
    return pos + pad + 4 + len(raw)


def _get_string(data: bytes, pos: int, ros_type: str) -> tuple[str, int]:
    pos += -pos % 4
    (n,) = struct.unpack_from("<I", data, 4 + pos)
    raw = data[4 + pos + 4:4 + pos + 4 + n]
    if n == 0 or len(raw) != n or raw[-1] != 0:
        raise ValueError(f"{ros_type}: malformed string at byte {pos}")
    return raw[:-1].decode(), pos + 4 + n


def _put(out: bytearray, pos: int, kind: str, value: object) -> int:
    """Append a string or sequence leaf at payload offset ``pos``; the offset after it."""
    if kind == "string":
        return _put_string(out, pos, str(value))
    items = list(value)  # type: ignore[call-overload]
    pad = -pos % 4
    out += b"\x00" * pad + struct.pack("<I", len(items))
    pos += pad + 4
    element = kind[:-len(SEQUENCE_OF)]
    if element == "string":
        for text in items:
            pos = _put_string(out, pos, str(text))
        return pos
    if items:  # the elements' alignment, only where there are some (as Fast CDR and rosbags do)
        code = PRIMITIVES[element]
        pad = -pos % min(struct.calcsize(code), 8)
        packed = struct.pack(f"<{len(items)}{code}", *items)
        out += b"\x00" * pad + packed
        pos += pad + len(packed)
    return pos


def _get(data: bytes, pos: int, kind: str, ros_type: str) -> tuple[object, int]:
    """A string or sequence leaf read at payload offset ``pos``, and the offset after it."""
    if kind == "string":
        return _get_string(data, pos, ros_type)
    pos += -pos % 4
    (n,) = struct.unpack_from("<I", data, 4 + pos)
    pos += 4
    element = kind[:-len(SEQUENCE_OF)]
    if element == "string":
        texts = []
        for _ in range(n):
            text, pos = _get_string(data, pos, ros_type)
            texts.append(text)
        return texts, pos
    if not n:
        return [], pos
    code = PRIMITIVES[element]
    size = struct.calcsize(code)
    pos += -pos % min(size, 8)
    if 4 + pos + n * size > len(data):
        raise ValueError(f"{ros_type}: a sequence of {n} runs past the message's end")
    return list(struct.unpack_from(f"<{n}{code}", data, 4 + pos)), pos + n * size


class Codec:
    """CDR encoder and decoder of one message type over its flat leaf values (``paths`` gives their order)."""

    def __init__(self, ros_type: str) -> None:
        self.ros_type, self.dds_name = ros_type, dds_name(ros_type)
        flat = leaves(ros_type)
        self.paths = [p for p, _ in flat]
        self.kinds = [k for _, k in flat]
        self.index = {p: k for k, p in enumerate(self.paths)}
        self._parts: list[_Run | int] = []  # runs, and the leaf indices of strings and sequences
        start = 0
        for k, (_, kind) in enumerate([*flat, ("", "string")]):
            if _variable(kind):
                if k > start:
                    self._parts.append(_run([kd for _, kd in flat[start:k]], start))
                if k < len(flat):
                    self._parts.append(k)
                start = k + 1
        self.defaults = [("" if kind == "string" else [] if _variable(kind) else 0) for kind in self.kinds]

    def encode(self, values: Sequence[object]) -> bytes:
        """The serialized message (header included, padded to 4 bytes as DDS sends it) of the leaf values."""
        return self.layout(values)[0]

    def layout(self, values: Sequence[object]) -> tuple[bytes, list[int]]:
        """The serialized message and the byte offset of each leaf in it (a string's or sequence's: its
        length's)."""
        out, pos = bytearray(HEADER), 0
        offsets = [0] * len(self.paths)
        for part in self._parts:
            if isinstance(part, int):
                offsets[part] = 4 + pos + (-pos % 4)
                pos = _put(out, pos, self.kinds[part], values[part])
            else:
                pad = -pos % part.align
                pos += pad
                packer = part.packers[pos % 8]
                offsets[part.first:part.first + part.count] = [4 + pos + at for at in part.offsets[pos % 8]]
                out += b"\x00" * pad + packer.pack(*values[part.first:part.first + part.count])
                pos += packer.size
        out += b"\x00" * (-len(out) % 4)
        return bytes(out), offsets

    def decode(self, data: bytes) -> list[object]:
        """The leaf values of a serialized message (ValueError for one that is not this type's CDR_LE)."""
        if data[:2] != HEADER[:2]:
            raise ValueError(f"{self.ros_type}: not little-endian plain CDR (encapsulation {data[:2].hex()})")
        values: list[object] = []
        pos = 0
        try:
            for part in self._parts:
                if isinstance(part, int):
                    value, pos = _get(data, pos, self.kinds[part], self.ros_type)
                    values.append(value)
                else:
                    pos += -pos % part.align
                    packer = part.packers[pos % 8]
                    values += packer.unpack_from(data, 4 + pos)
                    pos += packer.size
        except (struct.error, UnicodeDecodeError) as exc:
            raise ValueError(f"{self.ros_type}: truncated or malformed ({exc})") from None
        return values

    def values(self, **fields: object) -> list[object]:
        """Leaf values with the named ones set (dotted paths with "__" for "."), the rest zero or empty."""
        out = list(self.defaults)
        for key, value in fields.items():
            out[self.index[key.replace("__", ".")]] = value
        return out


CODECS = {name: Codec(name) for name in DEFINITIONS}


class Template:
    """A message whose strings are fixed (frame ids): its bytes made once, then runs of its numbers packed in
    place, which is what a bridge sends at every step."""

    def __init__(self, codec: Codec, values: Sequence[object]) -> None:
        encoded, self._offsets = codec.layout(values)
        self.data, self.codec = bytearray(encoded), codec

    def field(self, path: str, count: int = 1) -> tuple[struct.Struct, int]:
        """(packer, offset) of ``count`` consecutive leaves from ``path``, all of one size and unpadded."""
        first = self.codec.index[path]
        kinds = self.codec.kinds[first:first + count]
        if any(map(_variable, kinds)) or len(kinds) != count:
            raise ValueError(f"{self.codec.ros_type}: {count} leaves from {path} are not one unpadded run")
        packer = struct.Struct("<" + "".join(PRIMITIVES[k] for k in kinds))
        start = self._offsets[first]
        size = struct.calcsize(PRIMITIVES[kinds[0]])
        if packer.size != count * size or self._offsets[first + count - 1] - start != packer.size - size:
            raise ValueError(f"{self.codec.ros_type}: {count} leaves from {path} are not one unpadded run")
        return packer, start


def stamp(t: float) -> tuple[int, int]:
    """builtin_interfaces/Time (sec, nanosec) of a time in seconds, to the nanosecond."""
    ns = round(t * 1e9)
    return ns // 1_000_000_000, ns % 1_000_000_000


def nanoseconds(sec: int, nanosec: int) -> int:
    return sec * 1_000_000_000 + nanosec
