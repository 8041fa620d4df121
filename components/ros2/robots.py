"""The robots' side of the ROS 2 swarm bridge: topics, message kinds and their fields, shared by the RosSwarm
FMU and ``hsi-cosim ros-swarm`` (docs/ros2.md).

Robot i (1..n) has a namespace from a pattern (``robot_{i}``): its command on ``<ns>/force``
(geometry_msgs/Wrench or WrenchStamped) or ``<ns>/cmd_vel`` (Twist or TwistStamped), its state on
``<ns>/odom`` (nav_msgs/Odometry), or geometry_msgs/PoseStamped on ``<ns>/pose`` with TwistStamped on
``<ns>/twist`` (or alone: ``pose_only``, the velocity then estimated from the poses). A planar robot's two
coordinates are x and y; a third is z. The lockstep clock is ``/clock`` (rosgraph_msgs/Clock).
"""
from __future__ import annotations

from dataclasses import dataclass
from typing import TYPE_CHECKING

from components.ros2.messages import CODECS, Template, nanoseconds

if TYPE_CHECKING:
    from components.ros2.link import Link

AXES = ("x", "y", "z")
CLOCK_TOPIC, CLOCK_TYPE = "clock", "rosgraph_msgs/msg/Clock"
FRAME = "odom"  # the world frame of the robots' positions and of the commands


@dataclass(frozen=True)
class Kind:
    """A message kind the bridge speaks: its ROS type, topic suffix and the dotted prefix of its vector."""
    ros_type: str
    suffix: str
    vector: str  # the leaves f"{vector}.x" ... carry the robot's coordinates
    stamped: bool


COMMANDS = {
    "wrench": Kind("geometry_msgs/msg/Wrench", "force", "force", False),
    "wrench_stamped": Kind("geometry_msgs/msg/WrenchStamped", "force", "wrench.force", True),
    "twist": Kind("geometry_msgs/msg/Twist", "cmd_vel", "linear", False),
    "twist_stamped": Kind("geometry_msgs/msg/TwistStamped", "cmd_vel", "twist.linear", True),
}
ODOMETRY = Kind("nav_msgs/msg/Odometry", "odom", "pose.pose.position", True)
POSE = Kind("geometry_msgs/msg/PoseStamped", "pose", "pose.position", True)
TWIST = Kind("geometry_msgs/msg/TwistStamped", "twist", "twist.linear", True)
# a state's messages: one, or a pose and its twist; "pose_only": a pose whose velocity the bridge estimates
STATES = {"odometry": (ODOMETRY,), "pose": (POSE, TWIST), "pose_only": (POSE,)}
ORIENTATION = {ODOMETRY: "pose.pose.orientation.w", POSE: "pose.orientation.w"}  # set to 1: the identity


def check_pattern(pattern: str) -> str | None:
    """Why a namespace pattern cannot name n robots, or None."""
    if "{i}" not in pattern:
        return f"must contain {{i}} (the robot's number 1..n), got {pattern!r}"
    try:
        pattern.format(i=1)
    except (KeyError, IndexError, ValueError) as exc:
        return f"is not a pattern with only {{i}} in braces ({exc}), got {pattern!r}"
    if any(c.isspace() for c in pattern) or pattern.startswith("~"):
        return f"must be a ROS 2 name without spaces or ~, got {pattern!r}"
    return None


def topic(pattern: str, i: int, kind: Kind) -> str:
    """The topic of robot i (1-based) for a kind: e.g. robot_1/odom."""
    return f"{pattern.format(i=i).strip('/')}/{kind.suffix}"


class Outgoing:
    """One robot's message of a kind with its strings fixed (frame ids): the vector, the rates (Odometry's
    twist.twist.linear) and the stamp packed in place into bytes made once (messages.Template)."""

    def __init__(self, kind: Kind, r: int, frame: str = FRAME, child: str = "") -> None:
        codec = CODECS[kind.ros_type]
        fields: dict[str, object] = {"header.frame_id": frame} if kind.stamped else {}
        if kind in ORIENTATION:
            fields[ORIENTATION[kind]] = 1.0
        if kind is ODOMETRY:
            fields["child_frame_id"] = child
        self.template = Template(codec, codec.values(**fields))
        self._vector = self.template.field(f"{kind.vector}.x", r)
        self._rates = self.template.field("twist.twist.linear.x", r) if kind is ODOMETRY else None
        self._stamp = self.template.field("header.stamp.sec", 2) if kind.stamped else None

    def encode(self, v: list[float], t_ns: int = 0, rates: list[float] | None = None) -> bytes:
        data = self.template.data
        packer, at = self._vector
        packer.pack_into(data, at, *v)
        if rates is not None and self._rates is not None:
            packer, at = self._rates
            packer.pack_into(data, at, *rates)
        if self._stamp is not None:
            packer, at = self._stamp
            packer.pack_into(data, at, *divmod(t_ns, 1_000_000_000))
        return bytes(data)


class Incoming:
    """The robot's vector, rates (Odometry) and stamp (stamped kinds) from a message's decoded leaves."""

    def __init__(self, kind: Kind, r: int) -> None:
        ix = CODECS[kind.ros_type].index
        self.at = [ix[f"{kind.vector}.{a}"] for a in AXES[:r]]
        self.rate_at = [ix[f"twist.twist.linear.{a}"] for a in AXES[:r]] if kind is ODOMETRY else []
        self.stamp = (ix["header.stamp.sec"], ix["header.stamp.nanosec"]) if kind.stamped else None

    def vector(self, values: list) -> list[float]:
        return [values[k] for k in self.at]

    def rates(self, values: list) -> list[float]:
        return [values[k] for k in self.rate_at]

    def stamp_ns(self, values: list) -> int:
        assert self.stamp is not None
        return nanoseconds(values[self.stamp[0]], values[self.stamp[1]])


class StateReceiver:
    """Robot i's states from its topics: (stamp ns, q, dq) of each Odometry, or of each PoseStamped whose
    TwistStamped of the same stamp has come too (halves older than a complete state are dropped); dq is empty
    for a PoseStamped alone (pose_only)."""

    def __init__(self, link: Link, pattern: str, i: int, state: str, r: int) -> None:
        self.kinds = STATES[state]
        self.topic = topic(pattern, i, self.kinds[0])
        self.readers = [link.reader(topic(pattern, i, k), k.ros_type) for k in self.kinds]
        self.incoming = [Incoming(k, r) for k in self.kinds]
        self._halves: tuple[dict[int, list[float]], dict[int, list[float]]] = ({}, {})

    def take(self) -> list[tuple[int, list[float], list[float]]]:
        if len(self.readers) == 1:
            at = self.incoming[0]
            return [(at.stamp_ns(v), at.vector(v), at.rates(v)) for v in self.readers[0].take()]
        for reader, at, half in zip(self.readers, self.incoming, self._halves):
            for values in reader.take():
                half[at.stamp_ns(values)] = at.vector(values)
        poses, twists = self._halves
        done = sorted(poses.keys() & twists.keys())
        out = [(ns, poses.pop(ns), twists.pop(ns)) for ns in done]
        if done:
            for half in self._halves:
                for ns in [ns for ns in half if ns < done[-1]]:
                    del half[ns]
        return out

    @property
    def malformed(self) -> int:
        return sum(reader.malformed for reader in self.readers)

    def served(self) -> bool:
        """Whether every topic of the state has a publisher."""
        return all(reader.entity.get_matched_publications() for reader in self.readers)


class StatePublisher:
    """Robot i's state on its topics, as StateReceiver takes it."""

    def __init__(self, link: Link, pattern: str, i: int, state: str, r: int) -> None:
        child = pattern.format(i=i).strip("/")
        kinds = STATES[state]
        self.writers = [link.writer(topic(pattern, i, k), k.ros_type) for k in kinds]
        self.messages = [Outgoing(k, r, child=child) for k in kinds]

    def publish(self, q: list[float], dq: list[float], t_ns: int) -> None:
        if len(self.writers) == 1:
            self.writers[0].send(self.messages[0].encode(q, t_ns, dq))
            return
        (pose, twist), (pose_message, twist_message) = self.writers, self.messages
        pose.send(pose_message.encode(q, t_ns))
        twist.send(twist_message.encode(dq, t_ns))
