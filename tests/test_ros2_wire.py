"""The ROS 2 bridge's wire (docs/ros2.md): every message's CDR against rosbags, an independent implementation of
ROS 2's message definitions and CDR; the type hashes; the DDS types; states paired by stamp; the configuration."""
import time

import numpy as np
import pytest

pytest.importorskip("cyclonedds", reason="the ROS 2 bridge needs cyclonedds (pip install 'hsi-cosim[ros]')")
rosbags = pytest.importorskip("rosbags.typesys", reason="rosbags checks the CDR bytes")

from components.ros2 import link, robots  # noqa: E402
from components.ros2.messages import CODECS, DEFINITIONS, Template, leaves, type_hash  # noqa: E402

STORE = rosbags.get_typestore(rosbags.Stores.ROS2_JAZZY)
# the haptic drivers' message, from omni_msgs/msg/OmniFeedback.msg
STORE.register(rosbags.get_types_from_msg("geometry_msgs/Vector3  force\ngeometry_msgs/Vector3  position",
                                          "omni_msgs/msg/OmniFeedback"))


def random_values(ros_type: str, rng: np.random.Generator) -> list[object]:
    """Leaf values of every kind: strings of lengths that move the alignment after them."""
    out: list[object] = []
    for _, kind in leaves(ros_type):
        if kind == "string":
            out.append("frame_" + "x" * int(rng.integers(0, 9)))
        elif kind == "string[]":
            out.append(["j" * int(rng.integers(1, 7)) for _ in range(rng.integers(0, 4))])
        elif kind.endswith("[]"):  # lengths 0..3: an empty one must not align what follows
            out.append(rng.normal(size=rng.integers(0, 4)).tolist())
        elif kind == "int32":
            out.append(int(rng.integers(-2**31, 2**31)))
        elif kind == "uint32":
            out.append(int(rng.integers(0, 2**32)))
        else:
            out.append(float(rng.normal() * 10.0 ** rng.integers(-3, 4)))
    return out


@pytest.mark.parametrize("ros_type", sorted(DEFINITIONS))
def test_every_message_is_the_bytes_rosbags_makes_and_decodes_from_them(ros_type):
    # our definitions are rosbags' (field names and order, from the .msg files)
    assert [f for f, _ in DEFINITIONS[ros_type]] == [f[0] for f in STORE.fielddefs[ros_type][1]]
    rng = np.random.default_rng(abs(hash(ros_type)) % 2**32)
    codec = CODECS[ros_type]
    for _ in range(5):
        values = random_values(ros_type, rng)
        ours = codec.encode(values)
        flat = _flatten(STORE.deserialize_cdr(ours, ros_type))
        assert flat == values  # rosbags decodes what we send, every leaf
        theirs = bytes(STORE.serialize_cdr(STORE.deserialize_cdr(ours, ros_type), ros_type))
        assert ours == theirs + b"\x00" * (-len(theirs) % 4)  # DDS pads the sample to 4 bytes
        assert codec.decode(theirs) == values


def _flatten(message) -> list[object]:
    out: list[object] = []
    kinds = dict(DEFINITIONS[message.__msgtype__])
    for name in message.__dataclass_fields__:
        if name == "__msgtype__":
            continue
        value = getattr(message, name)
        if hasattr(value, "__dataclass_fields__"):
            out += _flatten(value)
        elif isinstance(kinds[name], tuple) and kinds[name][1] is None:  # a sequence: one leaf
            out.append(list(np.asarray(value).tolist()))
        elif isinstance(value, np.ndarray):
            out += value.tolist()
        else:
            out.append(value)
    return out


def test_the_dds_types_serialize_as_the_codecs_and_a_template_packs_in_place():
    """The cyclonedds data types (what discovery announces) and the codecs are one definition."""
    types = link._idl_types()
    rng = np.random.default_rng(3)
    for ros_type, cls in types.items():
        values = random_values(ros_type, rng)
        data = CODECS[ros_type].encode(values)
        assert cls.deserialize(data).serialize() == data, ros_type
    message = robots.Outgoing(robots.ODOMETRY, 2, child="robot_3")
    data = message.encode([1.5, -2.5], 7_000_000_123, [0.25, 4.0])
    values = CODECS["nav_msgs/msg/Odometry"].decode(data)
    incoming = robots.Incoming(robots.ODOMETRY, 2)
    assert incoming.vector(values) == [1.5, -2.5] and incoming.rates(values) == [0.25, 4.0]
    assert incoming.stamp_ns(values) == 7_000_000_123
    assert values[1:3] == [123, "odom"] and "robot_3" in values
    with pytest.raises(ValueError, match="not one unpadded run"):
        Template(CODECS["nav_msgs/msg/Odometry"], CODECS["nav_msgs/msg/Odometry"].defaults).field(
            "header.stamp.nanosec", 2)


def test_a_state_waits_for_both_halves_of_its_stamp():
    """PoseStamped and TwistStamped of one stamp make a state, in whichever order they come; a half older
    than a complete state is dropped."""
    a, b = link.Link(223, "", print), link.Link(223, "", print)
    try:
        publisher = robots.StatePublisher(a, "robot_{i}", 1, "pose", 2)
        receiver = robots.StateReceiver(b, "robot_{i}", 1, "pose", 2)
        assert a.matched(10.0) and b.matched(10.0)
        pose, twist = publisher.writers
        pose_message, twist_message = publisher.messages
        twist.send(twist_message.encode([0.5, 0.25], 2_000))  # the twist first
        pose.send(pose_message.encode([9.0, 9.0], 1_000))  # a pose whose twist never comes
        time.sleep(0.2)
        assert receiver.take() == []
        pose.send(pose_message.encode([1.0, 2.0], 2_000))
        time.sleep(0.2)
        assert receiver.take() == [(2_000, [1.0, 2.0], [0.5, 0.25])]
        assert all(not half for half in receiver._halves)  # the lone pose of 1 us went with it
    finally:
        a.close()
        b.close()


def test_every_domain_id_gets_participant_ports_that_exist():
    """RTPS unicast ports are 7400 + 250 domain + 10 + 2 index (+ 1): on the highest domains fewer indices."""
    for domain in (0, 101, 231, 232):
        index = link.max_participant_index(domain)
        assert 7400 + 250 * domain + 11 + 2 * index <= 65535 < 7400 + 250 * domain + 11 + 2 * (index + 1) or \
            index == 64
        assert f"<MaxAutoParticipantIndex>{index}<" in link.config_xml("lo", domain)
    assert link.max_participant_index(232) == 62


def test_a_users_cyclonedds_uri_is_honoured_and_said(monkeypatch):
    said: list[str] = []
    monkeypatch.setenv("CYCLONEDDS_URI", link.config_xml())
    dds = link.Link(221, "", said.append)
    try:
        assert dds.config == "CYCLONEDDS_URI" and len(said) == 1 and "$CYCLONEDDS_URI" in said[0]
    finally:
        dds.close()


def test_the_type_hashes_are_rosbags_and_every_endpoint_announces_its_own():
    """RIHS01 (REP 2011) from our definitions equals rosbags' from its .msg files; a peer sees it in the
    endpoint's USER_DATA as ROS 2 from Iron writes it."""
    for ros_type in DEFINITIONS:
        assert type_hash(ros_type) == STORE.hash_rihs01(ros_type), ros_type
    a, b = link.Link(222, "", print), link.Link(222, "", print)
    try:
        writer = a.writer("robot_1/odom", "nav_msgs/msg/Odometry")
        reader = b.reader("robot_1/odom", "nav_msgs/msg/Odometry")
        assert b.matched(10.0) and a.matched(10.0)
        (handle,) = reader.entity.get_matched_publications()
        endpoint = reader.entity.get_matched_publication_data(handle)
        from cyclonedds.core import Policy

        assert endpoint.qos[Policy.Userdata].data == f"typehash={type_hash('nav_msgs/msg/Odometry')};".encode()
        assert endpoint.type_name == "nav_msgs::msg::dds_::Odometry_" and writer.entity.get_matched_subscriptions()
    finally:
        a.close()
        b.close()
