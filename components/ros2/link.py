"""DDS for the ROS 2 bridges, with Eclipse Cyclone DDS's Python binding and no ROS installation (docs/ros2.md).

A ROS 2 topic ``/robot_1/odom`` is the DDS topic ``rt/robot_1/odom`` of the message's DDS type
(components/ros2/messages.py); its QoS here is ROS 2's default profile (reliable, keep last 10,
volatile), which every ROS 2 publisher and subscription of that profile matches. The message types are
declared to DDS from the same definitions as the codecs (their type objects for discovery); samples go
through Cyclone's raw serialized-data calls (``ddspy_write``, ``ddspy_take`` of cyclonedds 11.0.1,
pinned) so that the codecs, not the binding's generic serializer, encode them.

Security: DDS has no authentication unless DDS Security is configured. The configuration made here keeps
the link on the loopback interface, multicast off, peers listed (127.0.0.1 only), so no other machine can
join; another interface is used only when named (discovery there by multicast), with a warning that the
link is then unauthenticated. A user's own ``CYCLONEDDS_URI`` (DDS Security, say) is honoured instead, and
said.
"""
from __future__ import annotations

import os
import socket
import time
from collections.abc import Callable
from dataclasses import dataclass
from types import new_class
from typing import Any

from components.ros2.messages import CODECS, DEFINITIONS, PRIMITIVES, Codec, dds_name, type_hash

DOMAIN_MAX = 232  # the highest DDS domain id a participant's ports allow (RTPS port mapping, PB 7400, DG 250)
ANY = 0xFFFFFFFF  # sample, view and instance state: any


def interfaces() -> list[str]:
    """The network interfaces of this machine."""
    return [name for _, name in socket.if_nameindex()]


def max_participant_index(domain_id: int) -> int:
    """The highest participant index whose unicast ports (RTPS: 7400 + 250 domain + 10 + 2 index, + 1) are UDP
    ports: 64, fewer on the highest domains (62 on domain 232)."""
    return min(64, (65535 - 7411 - 250 * domain_id) // 2)


def config_xml(interface: str = "lo", domain_id: int = 0) -> str:
    """Cyclone DDS configuration of one interface: on loopback, multicast off and 127.0.0.1 the only peer (no
    other machine can join); on another, multicast discovery there, as ROS 2 nodes do by default."""
    loopback = interface == "lo"
    peers = '<Peers><Peer address="127.0.0.1"/></Peers>' if loopback else ""
    return ('<CycloneDDS><Domain id="any"><General><Interfaces>'
            f'<NetworkInterface name="{interface}"/></Interfaces><AllowMulticast>{"false" if loopback else "true"}'
            '</AllowMulticast></General><Discovery><ParticipantIndex>auto</ParticipantIndex>'
            f'<MaxAutoParticipantIndex>{max_participant_index(domain_id)}</MaxAutoParticipantIndex>{peers}'
            '</Discovery></Domain></CycloneDDS>')


def check_domain(domain_id: float) -> str | None:
    """Why ``domain_id`` is not a DDS domain id, or None."""
    if domain_id != int(domain_id) or not 0 <= domain_id <= DOMAIN_MAX:
        return f"must be a whole number in 0 to {DOMAIN_MAX} (a DDS domain id), got {domain_id:g}"
    return None


def check_interface(interface: str) -> str | None:
    if interface and interface not in interfaces():
        return f"no network interface {interface!r} on this machine (it has {', '.join(interfaces())})"
    return None


def _idl_types() -> dict[str, type]:
    """The cyclonedds data types of DEFINITIONS (built once per process: the binding registers them)."""
    import cyclonedds.idl as idl
    import cyclonedds.idl.annotations as annotate
    import cyclonedds.idl.types as types

    made: dict[str, type] = {}

    def of(kind: object) -> object:
        if isinstance(kind, tuple) and kind[1] is None:
            return types.sequence[of(kind[0])]
        if isinstance(kind, tuple):
            return types.array[getattr(types, kind[0]), kind[1]]
        if kind == "string":
            return str
        if kind in DEFINITIONS:
            return build(str(kind))
        assert kind in PRIMITIVES, kind
        return bool if kind == "bool" else getattr(types, str(kind))

    def build(name: str) -> type:
        if name not in made:
            fields = {f: of(k) for f, k in DEFINITIONS[name]}
            cls = new_class(name.rsplit("/", 1)[-1], (idl.IdlStruct,), {"typename": dds_name(name)},
                            lambda ns: ns.update(__annotations__=fields, __module__=__name__))
            made[name] = annotate.final(dataclass(cls))
        return made[name]

    for name in DEFINITIONS:
        build(name)
    return made


class Link:
    """One DDS participant of a bridge: its writers and readers of ROS 2 topics, raw CDR through the codecs.

    ``interface``: '' for loopback only; another name joins that interface (unauthenticated: ``warn`` says so
    once). ``warn`` takes the lines a user must see (the FMU's logger, the console)."""

    def __init__(self, domain_id: int, interface: str = "", warn: Callable[[str], None] = print) -> None:
        import cyclonedds
        from cyclonedds import _clayer
        from cyclonedds.core import Policy
        from cyclonedds.domain import Domain, DomainParticipant
        from cyclonedds.util import duration

        self._lib = _clayer
        # A DDS domain is the process's: one Domain object per id for the process's lifetime, kept on the
        # binding (every FMU build carries its own copy of this module), so no FMU's end deletes another's
        domains = cyclonedds.__dict__.setdefault("_hsi_cosim_domains", {})
        user = os.environ.get("CYCLONEDDS_URI")
        if user:
            self.config = "CYCLONEDDS_URI"
            warn(f"DDS: using the configuration of $CYCLONEDDS_URI ({user[:80]}), not the loopback-only one")
        else:
            self.config = interface or "lo"
            if interface and interface != "lo":
                warn(f"DDS on interface {interface}: the link is unauthenticated (no DDS Security); anyone on that "
                     "network can read and send commands and states")
            if domain_id not in domains:
                domains[domain_id] = (Domain(domain_id, config_xml(self.config, domain_id)), self.config)
            elif domains[domain_id][1] != self.config:
                warn(f"DDS domain {domain_id} of this process is on interface {domains[domain_id][1]} already; "
                     f"{self.config} is not joined")
        self.participant = DomainParticipant(domain_id)
        # ROS 2's default profile; each endpoint adds its type's hash (USER_DATA), as ROS 2 from Iron does
        self._policies = (Policy.Reliability.Reliable(duration(seconds=1)), Policy.History.KeepLast(10),
                          Policy.Durability.Volatile)
        if "_hsi_cosim_types" not in cyclonedds.__dict__:
            cyclonedds.__dict__["_hsi_cosim_types"] = _idl_types()
        self._types = cyclonedds.__dict__["_hsi_cosim_types"]
        self._topics: dict[str, Any] = {}
        self.writers: list[Writer] = []
        self.readers: list[Reader] = []
        self._waitsets: list[Any] = []  # read conditions and waitsets

    def qos(self, ros_type: str) -> Any:
        """An endpoint's QoS: the default profile and USER_DATA "typehash=RIHS01_...;" of its type."""
        from cyclonedds.core import Policy, Qos

        return Qos(*self._policies, Policy.Userdata(f"typehash={type_hash(ros_type)};".encode()))

    def _topic(self, name: str, ros_type: str) -> Any:
        from cyclonedds.topic import Topic

        if name not in self._topics:
            self._topics[name] = Topic(self.participant, "rt/" + name.lstrip("/"), self._types[ros_type])
        return self._topics[name]

    def writer(self, topic: str, ros_type: str) -> Writer:
        from cyclonedds.pub import DataWriter

        w = Writer(DataWriter(self.participant, self._topic(topic, ros_type), qos=self.qos(ros_type)), CODECS[ros_type],
                   self._lib.ddspy_write)
        self.writers.append(w)
        return w

    def reader(self, topic: str, ros_type: str) -> Reader:
        from cyclonedds.sub import DataReader

        r = Reader(DataReader(self.participant, self._topic(topic, ros_type), qos=self.qos(ros_type)), CODECS[ros_type],
                   self._lib.ddspy_take)
        self.readers.append(r)
        return r

    def drop(self, reader: Reader) -> None:
        """Delete a reader (a probe)."""
        self.readers.remove(reader)
        reader.entity.__del__()

    def waitset(self, readers: list[Reader]) -> Callable[[float], None]:
        """A wait, at most ``seconds``, for a sample on any of ``readers``."""
        from cyclonedds.core import ReadCondition, WaitSet

        ws = WaitSet(self.participant)
        for r in readers:
            condition = ReadCondition(r.entity, ANY)
            ws.attach(condition)
            self._waitsets.append(condition)
        self._waitsets.append(ws)
        return lambda seconds: ws.wait(max(0, int(seconds * 1e9)))

    def matched(self, timeout: float, alone: float | None = None) -> bool:
        """Wait up to ``timeout`` (s) until every writer has a matched reader and every reader a writer; with
        ``alone``, give up after that long if no endpoint has matched at all (no peer there to wait for)."""
        start = time.monotonic()
        while True:
            writers = [bool(w.entity.get_matched_subscriptions()) for w in self.writers]
            readers = [bool(r.entity.get_matched_publications()) for r in self.readers]
            if all(writers) and all(readers):
                return True
            waited = time.monotonic() - start
            if waited >= timeout or (alone is not None and waited >= alone and not any(writers + readers)):
                return False
            time.sleep(0.005)

    def unmatched(self) -> list[str]:
        """The topics whose writer has no reader, or whose reader no writer."""
        return [w.entity.topic.name for w in self.writers if not w.entity.get_matched_subscriptions()] + \
            [r.entity.topic.name for r in self.readers if not r.entity.get_matched_publications()]

    def close(self) -> None:
        """Delete the participant and everything in it (the domain stays the process's). The binding keeps every
        entity in a registry of its own, so each is deleted here, not left to the garbage collector."""
        entities = [*self._waitsets, *(w.entity for w in self.writers), *(r.entity for r in self.readers),
                    *self._topics.values(), self.participant]
        self.writers.clear()
        self.readers.clear()
        self._waitsets.clear()
        self._topics.clear()
        self.participant = None
        for entity in entities:
            if entity is not None:
                entity.__del__()


class Writer:
    def __init__(self, entity: Any, codec: Codec, write: Callable[[Any, bytes], int]) -> None:
        self.entity, self.codec, self._write, self._ref = entity, codec, write, entity._ref

    def write(self, values: list[object]) -> None:
        self.send(self.codec.encode(values))

    def send(self, data: bytes) -> None:
        """Write a message serialized already (its codec's or a Template's bytes)."""
        ret = self._write(self._ref, data)
        if ret < 0:
            raise OSError(f"DDS write on {self.entity.topic.name} failed (return code {ret})")


class Reader:
    def __init__(self, entity: Any, codec: Codec, take: Callable[[Any, int, int], Any]) -> None:
        self.entity, self.codec, self._take, self._ref = entity, codec, take, entity._ref
        self.malformed = 0

    def take(self, n: int = 16) -> list[list[object]]:
        """The valid samples waiting, decoded (a malformed one is counted and dropped)."""
        got = self._take(self._ref, ANY, n)
        if isinstance(got, int):
            raise OSError(f"DDS take on {self.entity.topic.name} failed (return code {got})")
        out = []
        for data, info in got:
            if info.valid_data:
                try:
                    out.append(self.codec.decode(data))
                except ValueError:
                    self.malformed += 1
        return out
