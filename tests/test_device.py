"""The haptic-device path: the datagram format, the DeviceBridge FMU against the emulator on loopback."""
import os
import socket
import struct
import subprocess
import sys
import threading

import numpy as np
import pytest

from components.device import KEY_VARIABLE, STATE, TORQUE, DatagramError, Endpoint, decode, encode, load_key
from helpers import PAPER, ROOT, SCENARIOS
from hsi_cosim import scenario
from hsi_cosim.studies.emulator import DeviceEmulator
from hsi_cosim.studies.run import simulate

STOP = 10.0
KEY = bytes(range(32))
U_MAX = [400.0] * 3  # scenarios/device_emulator.json's limit for the paper's scaled arm


def test_datagrams_round_trip_and_bad_ones_are_refused_with_the_reason():
    data = encode(STATE, 7, 1.25, [1.0, 2.0, 3.0, 0.1, 0.2, 0.3], KEY)
    d = decode(data, STATE, KEY)
    assert (d.seq, d.time, d.values) == (7, 1.25, (1.0, 2.0, 3.0, 0.1, 0.2, 0.3)) and len(data) == 22 + 48 + 16
    bad_version = data[:4] + struct.pack("<H", 1) + data[6:]
    for raw, reason in [(data[:10], "short datagram: 10 bytes"), (bad_version, "version 1, expected 2"),
                        (data + b"\0" * 8, "size 94 bytes with 6 values"), (b"XXXX" + data[4:], "not an hsi-cosim"),
                        (encode(TORQUE, 1, 0.0, [0.0] * 4, KEY), "kind 1, expected 2")]:
        with pytest.raises(DatagramError, match=reason) as refused:
            decode(raw, STATE, KEY)
        assert refused.value.reason == "format"
    altered = data[:30] + bytes([data[30] ^ 1]) + data[31:]
    for raw, key in [(data, bytes(32)), (data, None), (altered, KEY), (encode(STATE, 7, 1.25, [0.0] * 6), KEY)]:
        with pytest.raises(DatagramError, match="MAC") as refused:
            decode(raw, STATE, key)
        assert refused.value.reason == "forged"


def test_the_key_comes_from_a_file_or_the_environment_and_is_never_echoed(tmp_path, monkeypatch):
    monkeypatch.delenv(KEY_VARIABLE, raising=False)
    assert load_key("") is None
    monkeypatch.setenv(KEY_VARIABLE, KEY.hex())
    assert load_key("") == KEY
    path = tmp_path / "device.key"
    path.write_text(bytes(range(16, 48)).hex() + "\n")
    assert load_key(str(path)) == bytes(range(16, 48))  # the file wins over the variable
    for text, why in [("00" * 8, "8 bytes, expected 16 to 64"), ("zz" * 20, "expected the key as hex")]:
        path.write_text(text)
        with pytest.raises(ValueError, match=why) as err:
            load_key(str(path))
        assert text not in str(err.value)
    with pytest.raises(ValueError, match="cannot read the key file"):
        load_key(str(tmp_path / "missing"))


def test_an_endpoint_takes_its_peers_datagrams_only_and_counts_the_rest():
    a = Endpoint(("127.0.0.1", 0), None, STATE, KEY)
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    stranger.bind(("127.0.0.1", 0))
    b = Endpoint(("127.0.0.1", 0), ("127.0.0.1", a.port), STATE, KEY)
    a.pin(("127.0.0.1", b.port))
    b.send(STATE, 3, 0.3, [0.0] * 6)
    stranger.sendto(encode(STATE, 4, 0.4, [0.0] * 6, KEY), ("127.0.0.1", a.port))
    b.sock.sendto(b"short", ("127.0.0.1", a.port))
    b.sock.sendto(encode(STATE, 5, 0.5, [0.0] * 6, bytes(32)), ("127.0.0.1", a.port))
    threading.Event().wait(0.05)
    got = [d.seq for d, _ in a.receive()]
    assert got == [3] and a.refused == {"format": 1, "forged": 1, "foreign": 1}
    for e in (a, b):
        e.close()
    stranger.close()


@pytest.fixture
def emulator(fmu_dir, request):
    options = {"u_max": U_MAX, **getattr(request, "param", {})}
    emu = DeviceEmulator(scenario.load(PAPER, None, fmu_dir), 0, **options)
    thread = threading.Thread(target=emu.serve, daemon=True)
    thread.start()
    yield emu
    emu.close()
    thread.join(timeout=2)


def bridged(fmu_dir, port, stop=STOP, **parameters):
    overrides = {"experiment.stop_time": stop, "master_arm.device_port": port,
                 **{f"master_arm.{k}": v for k, v in parameters.items()}}
    return simulate(scenario.load(SCENARIOS / "device_emulator.json", overrides, fmu_dir))


@pytest.mark.parametrize("emulator", [{"key": KEY}], indirect=True)
def test_the_bridge_in_lockstep_with_the_emulator_is_the_paper_system(fmu_dir, emulator, monkeypatch):
    """MasterArm + HumanOperator replaced by DeviceBridge + emulator, authenticated: the same run, to rounding."""
    monkeypatch.setenv(KEY_VARIABLE, KEY.hex())
    ours = simulate(scenario.load(PAPER, {"experiment.stop_time": STOP}, fmu_dir))
    theirs = bridged(fmu_dir, emulator.port, timeout=1.0)  # generous: a loaded machine must not make a step late
    assert not theirs.info.partial
    for sig in ("master_arm.X_l[1]", "master_arm.X_l[2]", "master_arm.X_l[3]", "swarm_ctrl.X_r[1]",
                "swarm_ctrl.X_r[3]"):
        a, b = ours.values[:, ours.columns.index(sig)], theirs.values[:, theirs.columns.index(sig)]
        assert np.max(np.abs(a - b)) < 1e-12 * np.ptp(a) + 1e-12, sig  # compiled arm kernel against numpy RK4
    device = theirs.summary["device"]["master_arm"]
    assert device["received"] == STOP / 0.005 == emulator.steps and device["late"] == 0
    assert sum(device["refused"].values()) == 0 and device["outages"] == 0 and device["saturated"] == 0
    assert emulator.bad == 0 and emulator.runs == 1


@pytest.mark.parametrize("emulator", [{"loss": 0.2, "reorder": 0.2, "seed": 3}], indirect=True)
def test_lost_and_reordered_replies_are_counted_and_the_newest_state_held(fmu_dir, emulator):
    result = bridged(fmu_dir, emulator.port, timeout=0.002, link_timeout=10.0)
    assert not result.info.partial  # the loop rides through 20 % lost and 20 % reordered replies
    last = dict(zip(result.columns, result.values[-1]))
    steps = STOP / 0.005
    assert last["master_arm.late"] >= emulator.dropped  # every lost reply is a late step (and the held-back ones)
    assert 0.15 * steps < emulator.dropped < 0.25 * steps and last["master_arm.out_of_order"] > 0
    # every reply is accepted, refused as older than the state held (a reordered one), or lost; a few in flight
    accepted, older = last["master_arm.received"], last["master_arm.out_of_order"]
    assert accepted + older + emulator.dropped == pytest.approx(steps, abs=3)


def test_a_second_run_against_the_same_emulator_starts_from_the_initial_state(fmu_dir, emulator):
    first = bridged(fmu_dir, emulator.port, stop=1.0, timeout=1.0)
    second = bridged(fmu_dir, emulator.port, stop=1.0, timeout=1.0)
    assert np.array_equal(first.values, second.values) and emulator.runs == 2


def test_the_emulator_refuses_clamps_and_keeps_running(emulator):
    """Short, wrong-kind and bad-step datagrams refused; a torque of 1e300 clamped; forgers from another socket
    ignored once the host is known; a step of h = 1000 s refused at once."""
    host, forger = (socket.socket(socket.AF_INET, socket.SOCK_DGRAM) for _ in range(2))
    address = ("127.0.0.1", emulator.port)
    host.settimeout(2.0)
    for raw in [b"short", encode(STATE, 0, 0.0, [0.0] * 6), encode(TORQUE, 0, 0.0, [0.0, 0.0, 0.0, -1.0]),
                encode(TORQUE, 0, 0.0, [0.0, 0.0, 0.0, 1000.0]), encode(TORQUE, 0, 0.0, [np.nan, 0.0, 0.0, 0.005])]:
        host.sendto(raw, address)
    host.sendto(encode(TORQUE, 0, 0.0, [1e300, -1e300, 0.0, 0.005]), address)
    reply = decode(host.recv(1024), STATE)
    assert reply.seq == 0 and reply.time == 0.005 and np.all(np.isfinite(reply.values))
    for k in range(200):
        forger.sendto(encode(TORQUE, k + 1, 0.005, [5000.0, 5000.0, 5000.0, 0.005]), address)
    host.sendto(encode(TORQUE, 1, 0.005, [0.0, 0.0, 0.0, 0.005]), address)
    assert decode(host.recv(1024), STATE).seq == 1
    assert emulator.refused["format"] == 2 and emulator.refused["step"] == 3 and emulator.refused["foreign"] == 200
    assert emulator.steps == 2 and emulator.saturated == 1
    host.close()
    forger.close()


def test_the_emulator_given_the_bridges_scenario_says_which_to_give(fmu_dir, capsys):
    from hsi_cosim.cli import main

    assert main(["--fmu-dir", str(fmu_dir), "device-emulator", str(SCENARIOS / "device_emulator.json")]) == 2
    err = capsys.readouterr().err.strip()
    assert "master_arm is DeviceBridge" in err and "scenarios/paper.json" in err and len(err.splitlines()) == 1


def test_the_reference_device_side_talks_to_the_bridge(slave, tmp_path, monkeypatch):
    """examples/device_side.py (standard library only) against the DeviceBridge: every state accepted."""

    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        port = s.getsockname()[1]
    env = {**os.environ, KEY_VARIABLE: KEY.hex()}
    device = subprocess.Popen([sys.executable, str(ROOT / "examples" / "device_side.py"), "--host", "127.0.0.1",
                               "--port", str(port)], env=env)
    try:
        for _ in range(100):  # until the device listens (its port taken), at most 10 s
            if _bound(port):
                break
            threading.Event().wait(0.1)
        monkeypatch.setenv(KEY_VARIABLE, KEY.hex())
        bridge = slave("DeviceBridge")
        bridge.set(device_port=port, timeout=1.0, local_host="127.0.0.1")
        bridge.init(u_l=[5.0, 0.0, 0.0])
        for _ in range(20):
            bridge.step(0.005)
        counts = {n: float(bridge.get(n)[0]) for n in ("received", "late", "forged", "bad", "saturated")}
    finally:
        device.terminate()
        device.wait(timeout=5)
    assert counts == {"received": 20.0, "late": 0.0, "forged": 0.0, "bad": 0.0, "saturated": 20.0}


def _bound(port: int) -> bool:
    """Whether some socket holds this UDP port on loopback."""
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        try:
            s.bind(("127.0.0.1", port))
        except OSError:
            return True
    return False
