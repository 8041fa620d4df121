"""The haptic-device path: the datagram format, the DeviceBridge FMU against the emulator on loopback."""
import socket
import struct
import threading

import numpy as np
import pytest

from components.device import STATE, TORQUE, DatagramError, Receiver, decode, encode
from conftest import SCENARIOS
from hsi_cosim import scenario
from hsi_cosim.studies.emulator import DeviceEmulator
from hsi_cosim.studies.run import simulate

STOP = 10.0


def test_datagrams_round_trip_and_bad_ones_are_refused_with_the_reason():
    data = encode(STATE, 7, 1.25, [1.0, 2.0, 3.0, 0.1, 0.2, 0.3])
    d = decode(data, STATE)
    assert (d.seq, d.time, d.values) == (7, 1.25, (1.0, 2.0, 3.0, 0.1, 0.2, 0.3)) and len(data) == 22 + 48
    bad_version = data[:4] + struct.pack("<H", 2) + data[6:]
    for raw, reason in [(data[:10], "short datagram: 10 bytes"), (bad_version, "version 2, expected 1"),
                        (data + b"\0" * 8, "size 78 bytes with 6 values"), (b"XXXX" + data[4:], "not an hsi-cosim"),
                        (encode(TORQUE, 1, 0.0, [0.0] * 4), "kind 1, expected 2")]:
        with pytest.raises(DatagramError, match=reason):
            decode(raw, STATE)
    a, b = socket.socketpair(socket.AF_UNIX, socket.SOCK_DGRAM)
    receiver = Receiver(b, STATE)
    for raw in [encode(STATE, 3, 0.3, [0.0] * 6), data[:10], encode(STATE, 2, 0.2, [0.0] * 6), bad_version,
                encode(STATE, 5, 0.5, [5.0] * 6)]:
        a.send(raw)
    receiver.drain()
    assert (receiver.received, receiver.bad, receiver.out_of_order) == (3, 2, 1) and receiver.newest.seq == 5
    a.close()
    b.close()


@pytest.fixture
def emulator(fmu_dir, request):
    options = getattr(request, "param", {})
    emu = DeviceEmulator(scenario.load(SCENARIOS / "paper.json", None, fmu_dir), 0, **options)
    thread = threading.Thread(target=emu.serve, daemon=True)
    thread.start()
    yield emu
    emu.close()
    thread.join(timeout=2)


def bridged(fmu_dir, port, **parameters):
    overrides = {"experiment.stop_time": STOP, "master_arm.device_port": port,
                 **{f"master_arm.{k}": v for k, v in parameters.items()}}
    return simulate(scenario.load(SCENARIOS / "device_emulator.json", overrides, fmu_dir))


def test_the_bridge_in_lockstep_with_the_emulator_is_the_paper_system(fmu_dir, emulator):
    """MasterArm + HumanOperator replaced by DeviceBridge + emulator: the same run, to rounding."""
    ours = simulate(scenario.load(SCENARIOS / "paper.json", {"experiment.stop_time": STOP}, fmu_dir))
    theirs = bridged(fmu_dir, emulator.port, timeout=1.0)  # generous: a loaded machine must not make a step late
    assert not theirs.info.partial
    for sig in ("master_arm.X_l[1]", "master_arm.X_l[2]", "master_arm.X_l[3]", "swarm_ctrl.X_r[1]",
                "swarm_ctrl.X_r[3]"):
        a, b = ours.values[:, ours.columns.index(sig)], theirs.values[:, theirs.columns.index(sig)]
        assert np.max(np.abs(a - b)) < 1e-12 * np.ptp(a) + 1e-12, sig  # compiled arm kernel against numpy RK4
    last = theirs.values[-1]
    assert last[theirs.columns.index("master_arm.received")] == STOP / 0.005 == emulator.steps
    assert last[theirs.columns.index("master_arm.late")] == 0


@pytest.mark.parametrize("emulator", [{"loss": 0.2, "reorder": 0.2, "seed": 3}], indirect=True)
def test_lost_and_reordered_replies_are_counted_and_the_newest_state_held(fmu_dir, emulator):
    result = bridged(fmu_dir, emulator.port, timeout=0.002)
    assert not result.info.partial  # the loop rides through 20 % lost and 20 % reordered replies
    last = dict(zip(result.columns, result.values[-1]))
    steps = STOP / 0.005
    assert last["master_arm.late"] >= emulator.dropped  # every lost reply is a late step (and the held-back ones)
    assert 0.15 * steps < emulator.dropped < 0.25 * steps and last["master_arm.out_of_order"] > 0
    assert last["master_arm.received"] + emulator.dropped == pytest.approx(steps, abs=3)  # a few still in flight


def test_the_emulator_refuses_and_counts_bad_datagrams(emulator):
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.settimeout(1.0)
        for raw in [b"short", encode(STATE, 0, 0.0, [0.0] * 6), encode(TORQUE, 0, 0.0, [0.0, 0.0, 0.0, -1.0])]:
            s.sendto(raw, ("127.0.0.1", emulator.port))
        s.sendto(encode(TORQUE, 0, 0.0, [0.0, 0.0, 0.0, 0.005]), ("127.0.0.1", emulator.port))
        reply = decode(s.recv(1024), STATE)
    assert reply.seq == 0 and reply.time == 0.005 and emulator.bad == 3 and emulator.steps == 1
