"""The haptic device over ROS 2 (docs/ros2.md): each driver's conventions (joint names and signs, the force's
message and frame), the velocity estimate's known answers, and RosDevice against `device-emulator --ros`: the
loop closes, the link is lost when the device falls silent, zero force on loss and at the end."""
import math
import subprocess
import threading
import time
from pathlib import Path

import numpy as np
import pytest

pytest.importorskip("cyclonedds", reason="the ROS 2 bridge needs cyclonedds (pip install 'hsi-cosim[ros]')")

from components import phantom_omni as omni  # noqa: E402
from components.ros2 import haptic, link  # noqa: E402
from components.ros2.messages import CODECS  # noqa: E402
from components.ros2.velocity import VelocityFilter  # noqa: E402
from helpers import build_fastdds  # noqa: E402
from hsi_cosim import scenario  # noqa: E402
from hsi_cosim.studies.ros_device import RosDeviceEmulator  # noqa: E402

PAPER = Path(__file__).resolve().parents[1] / "scenarios" / "paper.json"
ARM = {"l1": 25.0, "l2": 25.0, "u_max": [400.0] * 3, "f_max": 100.0}  # the paper's scaled arm


@pytest.mark.parametrize("name", sorted(haptic.DRIVERS))
def test_each_drivers_joint_states_and_force_are_read_as_it_writes_them(name):
    driver = haptic.DRIVERS[name]
    rng = np.random.default_rng(7)
    names = [*haptic.JOINTS, *haptic.GIMBAL]
    for _ in range(20):
        q = rng.uniform(-1.0, 1.0, 3)
        positions = haptic.state_from_joints(driver, q)
        assert positions[0] == driver.waist_sign * q[0] and positions[2] == q[2] - q[1]  # the drivers' mapping
        shuffled = rng.permutation(6)  # found by name, in whatever order the driver lists them
        got = haptic.joints_from_state(driver, [names[k] for k in shuffled], [positions[k] for k in shuffled])
        assert np.allclose(got, q, rtol=0.0, atol=1e-15)
        F, X = rng.normal(size=3), rng.normal(size=3)
        message = haptic.ForceMessage(driver)
        values = CODECS[driver.force_type].decode(message.encode(F, X, 123))
        assert np.array_equal(message.decode(values), F)
    assert haptic.joints_from_state(driver, ["waist", "shoulder"], [0.1, 0.2]) is None  # no elbow: refused
    assert haptic.joints_from_state(driver, names, [0.1]) is None  # positions that do not match the names


def test_the_force_is_in_each_drivers_frame_and_reaches_the_joint_torques():
    F = np.array([1.0, 2.0, 3.0])  # in the device's frame (OpenHaptics: x right, y up, z to the user)
    for name, expected in (("omni_common", [1.0, 2.0, 3.0]), ("geomagic_touch", [1.0, 2.0, 3.0]),
                           ("phantom_omni", [1.0, -3.0, 2.0])):  # that driver displays (F.x, F.z, -F.y)
        driver = haptic.DRIVERS[name]
        values = CODECS[driver.force_type].decode(haptic.ForceMessage(driver).encode(F, np.zeros(3), 0))
        at = CODECS[driver.force_type].index[f"{driver.force}.x"]
        assert values[at:at + 3] == expected, name
    q, u = np.array([-0.2, 0.1, 0.2]), np.array([5.0, -3.0, 2.0])
    J = omni.J_l(q, 0.134, 0.134)
    assert np.allclose(J.T @ haptic.joint_force(J, u), u, rtol=1e-12)  # F = J^-T u: the torques u, exactly
    clamped, was = haptic.clamp_norm(np.array([3.0, 4.0, 0.0]), 2.5)
    assert was and np.allclose(clamped, [1.5, 2.0, 0.0])  # the direction kept


def test_the_velocity_estimate_meets_a_constant_rate_as_its_first_order_filter_does():
    """q = v t sampled at irregular stamps: every difference is v exactly, so dq = v (1 - exp(-2 pi fc t))."""
    v, fc = np.array([0.5, -1.0, 2.0]), 20.0
    f = VelocityFilter(fc, np.zeros(3))
    rng = np.random.default_rng(1)
    t_ns = 1_000_000_000
    f.update(v * 1.0, t_ns)
    start = t_ns
    for _ in range(200):
        t_ns += int(rng.integers(500_000, 3_000_000))  # 0.5 to 3 ms apart, as a driver's stamps come
        dq = f.update(v * t_ns / 1e9, t_ns)
        expected = v * (1.0 - math.exp(-2 * math.pi * fc * (t_ns - start) / 1e9))
        assert np.allclose(dq, expected, rtol=1e-9, atol=1e-12)
    assert np.allclose(f.update(v * t_ns / 1e9, t_ns), dq)  # a stamp not newer changes nothing


def test_ros_device_against_the_emulated_driver_closes_the_loop_and_goes_limp_when_it_falls_silent(slave, fmu_dir):
    domain, h = 224, 0.002
    emulator = RosDeviceEmulator(scenario.load(PAPER, None, fmu_dir), domain_id=domain, rate=500.0,
                                 u_max=ARM["u_max"], warn=print)
    serving = threading.Thread(target=emulator.serve, daemon=True)
    serving.start()
    recorder = link.Link(domain, "", print)
    forces = recorder.reader("phantom/force_feedback", haptic.OMNI_FEEDBACK)
    device = slave("RosDevice")
    try:
        device.init(domain_id=domain, connect_timeout=10.0, link_timeout=0.05, **ARM)
        assert device.get("received")[0] >= 1 and device.get("link_lost")[0] == 0.0
        assert np.allclose(device.get("q_l"), [-0.2, 0.1, 0.2], atol=1e-12)  # the emulator's arm at its start
        u = np.array([20.0, -10.0, 5.0])
        # the device has found the emulator's states; the emulator's reader may find the device's forces later on
        # a busy machine (CI once took over 0.5 s): step until its run has started, 5 s at most
        deadline = time.monotonic() + 5.0
        while emulator.runs == 0 and time.monotonic() < deadline:
            device.set(u_l=u)
            device.step(h)
            time.sleep(h)
        for _ in range(250):  # 0.5 s of wall time
            device.set(u_l=u)
            device.step(h)
            time.sleep(h)
            F, q = device.get("F"), device.get("q_l")
            assert np.allclose(F, haptic.joint_force(omni.J_l(q, 25.0, 25.0), u), rtol=1e-12)  # F = J^-T u_l
        assert emulator.runs == 1 and np.allclose(emulator.u, u, rtol=0.02)  # J(q)^T F at the device: u_l
        # states come at the emulator's rate, fewer on a busy machine (this process runs both ends)
        assert device.get("received")[0] > 10 and not np.allclose(device.get("q_l"), [-0.2, 0.1, 0.2])
        assert device.get("stale")[0] == device.get("invalid")[0] == 0.0
        assert np.any(device.get("dq_l") != 0.0)  # velocities from the positions' differences
        emulator.close()  # the device falls silent
        serving.join(5.0)
        forces.take(64)
        received, deadline = device.get("received")[0], time.monotonic() + 5.0
        while device.get("link_lost")[0] == 0.0 and time.monotonic() < deadline:  # link_timeout, and a busy
            device.set(u_l=u)  # machine's delays
            device.step(h)
            time.sleep(h)
        assert device.get("link_lost")[0] == 1.0, (received, device.get("received")[0])
        assert device.get("outages")[0] >= 1.0  # (a busy machine may have lost it for a moment before)
        for _ in range(25):  # and zero force at every step since
            device.set(u_l=u)
            device.step(h)
            time.sleep(h)
        assert np.array_equal(device.get("F"), np.zeros(3))
        time.sleep(0.1)
        sent = forces.take(256)
        assert sent and all(v[:3] == [0.0, 0.0, 0.0] for v in sent[-50:])  # zero force, every step since
        device.close()
        time.sleep(0.1)
        assert forces.take(16)[-1][:3] == [0.0, 0.0, 0.0]  # and one last at the end
    finally:
        emulator.close()
        recorder.close()


@pytest.fixture(scope="module")
def fastdds_driver(tmp_path_factory) -> Path:
    """The Fast DDS driver stand-in, compiled here."""
    return build_fastdds("fastdds_driver.cpp", tmp_path_factory.getbasetemp())


def test_ros_device_against_a_driver_on_fast_dds_holds_its_joint_states_and_it_decodes_our_forces(
        slave, tmp_path, fastdds_driver):
    """RosDevice against a driver on eProsima Fast DDS and Fast CDR, with omni_common's JointState (names and
    positions as sequences): every q_l held is what the driver encoded, and every force it decoded is one
    that RosDevice sent, bit for bit both ways."""
    domain, h = 226, 0.002
    log = tmp_path / "driver.txt"  # a file, not a pipe: a full pipe would stall the driver
    with open(log, "w") as out:
        driver = subprocess.Popen([str(fastdds_driver), str(domain), "500", "120"], stdout=out,
                                  stderr=subprocess.PIPE, text=True)
    device = slave("RosDevice")
    held, sent = [], []
    try:
        deadline = time.monotonic() + 30
        while not log.read_text().startswith("ready\n") and driver.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        device.init(domain_id=domain, connect_timeout=20.0, q_min=[-3.0] * 3, q_max=[3.0] * 3, **ARM)
        u = np.array([20.0, -10.0, 5.0])
        deadline = time.monotonic() + 20  # exitInitializationMode gives up after PEER_WAIT_S where nothing has
        while time.monotonic() < deadline and (device.get("received")[0] == 0 or "force" not in log.read_text()):
            device.set(u_l=u)  # matched yet, and discovery of a peer of another DDS can take longer, each way:
            device.step(h)  # its states have come, and it has decoded a force
            sent.append(device.get("F").tolist())
            time.sleep(h)
        steps, deadline = 0, time.monotonic() + 20  # 200 steps, and (a loaded machine) more states than a history
        while steps < 200 or (device.get("received")[0] <= 10 and time.monotonic() < deadline):
            steps += 1
            device.set(u_l=u)
            device.step(h)
            held.append(device.get("q_l").tolist())
            sent.append(device.get("F").tolist())
            time.sleep(h)
        received = device.get("received")[0]
        time.sleep(0.1)  # the last forces' way to the driver
    finally:
        driver.kill()
        _, err = driver.communicate(timeout=30)
    states, forces = set(), []
    for line in log.read_text().splitlines()[1:]:
        kind, *values = line.split()
        if kind == "state":
            waist, shoulder, elbow = map(float, values[1:])
            states.add((waist / -1.0, shoulder, shoulder + elbow))  # omni_common's mapping, undone
        elif kind == "force":
            forces.append(tuple(map(float, values[:3])))
    counts = {name: device.get(name)[0] for name in ("received", "stale", "invalid", "malformed", "link_lost")}
    assert received > 10 and counts["invalid"] == 0.0, (counts, len(states), len(forces), driver.returncode, err)
    assert not [q for q in held if tuple(q) not in states]  # what Fast CDR encoded, we hold
    # forces decoded (one per step; a step holding its state repeats its force), each one that we sent
    assert len(forces) > 10 and set(forces) <= {tuple(F) for F in sent} | {(0.0, 0.0, 0.0)}


def test_a_state_refused_leaves_the_velocity_estimate_as_it_was(slave):
    """A joint state with NaN, one out of range and one not newer are refused and counted, and the velocity
    estimate of the states around them is what those alone give."""
    domain, driver = 227, haptic.DRIVERS["omni_common"]
    peer = link.Link(domain, "", print)
    writer = peer.writer("phantom/joint_states", haptic.JOINT_STATE)
    codec = CODECS[haptic.JOINT_STATE]
    names = [*haptic.JOINTS, *haptic.GIMBAL]

    def send(q: list[float], t_ns: int) -> None:
        values = codec.values(name=names, position=haptic.state_from_joints(driver, np.array(q)))
        values[0], values[1] = divmod(t_ns, 1_000_000_000)
        writer.write(values)

    device = slave("RosDevice")
    try:
        device.init(domain_id=domain, connect_timeout=0.01, link_timeout=0.05, **ARM)
        assert peer.matched(10.0)
        v = np.array([0.1, -0.2, 0.05])
        t0 = 10_000_000_000
        for k, ns in enumerate([t0, t0 + 1_000_000]):
            send((np.array([-0.2, 0.1, 0.2]) + v * k * 1e-3).tolist(), ns)
        send([math.nan, 0.1, 0.2], t0 + 2_000_000)  # not finite
        send([-0.2, 9.0, 0.2], t0 + 2_500_000)  # past q_max
        send([-0.2, 0.1, 0.2], t0 + 500_000)  # older than the state held
        send((np.array([-0.2, 0.1, 0.2]) + v * 2e-3).tolist(), t0 + 2_000_000)
        time.sleep(0.3)
        device.set(u_l=[0.0, 0.0, 0.0])
        device.step(0.001)
        assert device.get("received")[0] == 3 and device.get("invalid")[0] == 2 and device.get("stale")[0] == 1
        a = 1.0 - math.exp(-2 * math.pi * 20.0 * 1e-3)  # the filter's gain over 1 ms
        assert np.allclose(device.get("dq_l"), v * (1 - (1 - a) ** 2), rtol=1e-9)  # two differences of v
    finally:
        peer.close()
