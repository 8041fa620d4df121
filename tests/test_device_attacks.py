"""The device link under attack, on 127.0.0.1 only, every loop bounded in count and time.

A scripted device (the test's own socket, so the device's address) answers each TORQUE of the DeviceBridge
with a genuine state and, around it, what an attacker on the path could send; a third socket plays a
stranger. The bridge must refuse and count each, and its outputs must equal those of a clean run.
"""
import json
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from hypothesis import given, settings
from hypothesis import strategies as st

from components.device import KEY_VARIABLE, STATE, TORQUE, DatagramError, decode, encode
from helpers import PAPER, SCENARIOS
from hsi_cosim.cli import main
from hsi_cosim.studies.emulator import DeviceEmulator
from hsi_cosim.studies.run import simulate

H = 0.005
KEY = bytes(range(32))
U_MAX = [400.0] * 3  # scenarios/device_emulator.json's limit for the paper's scaled arm
Q0 = np.array([-0.2, 0.1, 0.2])


def free_port() -> int:
    with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
        s.bind(("127.0.0.1", 0))
        return s.getsockname()[1]


class ScriptedDevice:
    """Answers TORQUE k with the state q = Q0 + 1e-3 k, dq = 0, sending ``around(k, genuine)`` (a list of
    (when, datagram) with when "before" or "after") too; silent for the steps in ``silent``."""

    def __init__(self, key=KEY, around=None, silent=()):
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", 0))
        self.sock.settimeout(0.05)
        self.port = self.sock.getsockname()[1]
        self.key, self.around, self.silent = key, around or (lambda k, genuine: []), set(silent)
        self.torques: list[tuple[int, float, np.ndarray]] = []  # (seq, wall time, u_l)
        self.sent: dict[int, bytes] = {}
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self.serve, daemon=True)
        self.thread.start()

    def serve(self):
        deadline = time.monotonic() + 60
        while not self.stop.is_set() and time.monotonic() < deadline:
            try:
                data, host = self.sock.recvfrom(1024)
            except TimeoutError:
                continue
            d = decode(data, TORQUE, self.key)
            self.torques.append((d.seq, time.monotonic(), np.array(d.values[:3])))
            if d.values[3] == 0.0 or d.seq in self.silent:
                continue
            genuine = encode(STATE, d.seq, d.time + d.values[3], [*(Q0 + 1e-3 * d.seq), 0.0, 0.0, 0.0], self.key)
            self.sent[d.seq] = genuine
            extra = self.around(d.seq, genuine)
            for raw in [r for w, r in extra if w == "before"] + [genuine] + [r for w, r in extra if w == "after"]:
                self.sock.sendto(raw, host)

    def close(self):
        self.stop.set()
        self.thread.join(timeout=2)
        self.sock.close()


def run_bridge(slave, device, steps=40, u=(0.0, 0.0, 0.0), during=None, **parameters):
    """Step a DeviceBridge against the device; returns its q_l per step and its final counters."""
    bridge = slave("DeviceBridge")
    bridge.set(**{"device_port": device.port, "timeout": 0.2, **parameters})
    bridge.init(u_l=list(u))
    q = []
    for k in range(steps):
        if during:
            during(k)
        bridge.step(H)
        q.append(bridge.get("q_l"))
    names = ("received", "late", "out_of_order", "future", "invalid", "bad", "forged", "foreign", "saturated",
             "link_lost", "outages", "outage_time")
    return np.array(q), {n: float(bridge.get(n)[0]) for n in names}


@pytest.fixture
def keyed(monkeypatch):
    monkeypatch.setenv(KEY_VARIABLE, KEY.hex())


def clean(slave, steps=40):
    device = ScriptedDevice()
    try:
        return run_bridge(slave, device, steps)
    finally:
        device.close()


def test_a_clean_link_accepts_every_state(slave, keyed):
    q, counts = clean(slave)
    assert counts["received"] == 40 and counts["late"] == 0
    assert np.allclose(q[-1], Q0 + 1e-3 * 39)


def test_spoofed_states_from_another_socket_are_ignored_and_counted(slave, keyed):
    port = free_port()
    stranger = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)

    def spoof(k):  # well formed, with the key even: only the sender gives it away
        stranger.sendto(encode(STATE, k, (k + 1) * H, [0.5, 0.5, 0.5, 0.0, 0.0, 0.0], KEY), ("127.0.0.1", port))

    device = ScriptedDevice()
    try:
        q, counts = run_bridge(slave, device, during=spoof, local_port=port)
    finally:
        device.close()
        stranger.close()
    assert np.array_equal(q, clean(slave)[0]) and counts["foreign"] >= 39 and counts["received"] == 40


def test_a_forged_far_future_sequence_number_does_not_freeze_the_link(slave, keyed):
    forged = encode(STATE, 2**32 - 1, 1e9, [*Q0, 0.0, 0.0, 0.0], KEY)
    device = ScriptedDevice(around=lambda k, g: [("before", forged)] if k == 3 else [])
    try:
        q, counts = run_bridge(slave, device)
    finally:
        device.close()
    assert counts["future"] == 1 and counts["received"] == 40 and counts["late"] == 0
    assert np.array_equal(q, clean(slave)[0])


def test_replayed_genuine_datagrams_are_refused(slave, keyed):
    device = ScriptedDevice()
    device.around = lambda k, g: [("after", device.sent[k - 2]), ("before", device.sent[k - 1])] if k >= 2 else []
    try:
        q, counts = run_bridge(slave, device)
    finally:
        device.close()
    assert counts["out_of_order"] == 2 * 38 and counts["received"] == 40
    assert np.array_equal(q, clean(slave)[0])


def test_wrong_key_no_key_truncated_and_oversized_datagrams_are_refused_by_reason(slave, keyed):
    def around(k, genuine):
        state = [*Q0, 0.0, 0.0, 0.0]
        return [("before", encode(STATE, k, 0.0, state, bytes(32))), ("before", encode(STATE, k, 0.0, state)),
                ("before", genuine[:40]), ("after", genuine + b"\0" * 8)]

    device = ScriptedDevice(around=around)
    try:
        q, counts = run_bridge(slave, device)
    finally:
        device.close()
    assert counts["forged"] == 2 * 40 and counts["bad"] >= 2 * 39 and counts["received"] == 40
    assert np.array_equal(q, clean(slave)[0])


def test_nan_and_out_of_limit_values_are_refused(slave, keyed):
    def around(k, genuine):
        return [("before", encode(STATE, k, 0.0, values, KEY)) for values in
                ([np.nan, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 3.0, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0, 50.0])]

    device = ScriptedDevice(around=around)
    try:
        q, counts = run_bridge(slave, device)
    finally:
        device.close()
    assert counts["invalid"] == 3 * 40 and counts["received"] == 40 and np.all(np.isfinite(q))
    assert np.array_equal(q, clean(slave)[0])


def test_torques_beyond_u_max_are_saturated_before_they_leave(slave, keyed):
    device = ScriptedDevice()
    try:
        _, counts = run_bridge(slave, device, steps=10, u=(5.0, -5.0, 0.1))
    finally:
        device.close()
    sent = np.array([u for _, _, u in device.torques[:10]])
    assert np.array_equal(sent, np.tile([0.88, -0.44, 0.1], (10, 1))) and counts["saturated"] == 10


def test_a_silent_device_gets_zero_torque_within_link_timeout_and_the_link_comes_back(slave, keyed):
    """The device stops answering for 30 steps: zero torque within link_timeout plus one step, one outage."""
    device = ScriptedDevice(silent=range(5, 35))
    try:
        _, counts = run_bridge(slave, device, steps=50, u=(0.3, 0.2, 0.1), timeout=0.01, link_timeout=0.1)
    finally:
        device.close()
    seqs = {seq: (wall, u) for seq, wall, u in device.torques}
    zero = [seq for seq, (_, u) in sorted(seqs.items()) if np.all(u == 0)]
    assert zero and 5 < zero[0] < 35 and np.all(seqs[4][1] == [0.3, 0.2, 0.1])
    assert seqs[zero[0]][0] - seqs[5][0] <= 0.1 + 2 * 0.01 + 0.05  # link_timeout + one waited step, and slack
    assert np.all(seqs[49][1] == [0.3, 0.2, 0.1])  # torques resume once states come back
    assert counts["outages"] == 1 and counts["link_lost"] == 0 and counts["outage_time"] > 0


def test_a_link_outside_loopback_needs_a_key(slave, monkeypatch):
    monkeypatch.delenv(KEY_VARIABLE, raising=False)
    bridge = slave("DeviceBridge")
    bridge.set(device_host="192.0.2.1")  # TEST-NET-1: never reached, the bridge refuses before any send
    with pytest.raises(FMICallException):
        bridge.init()
    assert any("outside loopback" in m and "key" in m for m in bridge.messages)


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=200), st.sampled_from([TORQUE, STATE]), st.one_of(st.none(), st.binary(min_size=16,
                                                                                              max_size=64)))
def test_decode_of_arbitrary_bytes_refuses_or_decodes(data, kind, key):
    try:
        d = decode(data, kind, key)
    except DatagramError as exc:
        assert exc.reason in ("format", "forged")
    else:
        assert d.kind == kind and encode(kind, d.seq, d.time, d.values, key) == data


# ---- against the emulator ----------------------------------------------------------------------------------------

@pytest.fixture
def emulator(fmu_dir):
    from hsi_cosim import scenario

    emu = DeviceEmulator(scenario.load(PAPER, None, fmu_dir), 0, u_max=U_MAX, key=KEY)
    thread = threading.Thread(target=emu.serve, daemon=True)
    thread.start()
    yield emu
    emu.close()
    thread.join(timeout=2)


def cli_run(fmu_dir, tmp_path, port, *options, local_port=0, stop=4.0):
    scenario_file = json.loads((SCENARIOS / "device_emulator.json").read_text())
    scenario_file["instances"]["master_arm"]["parameters"].update(device_port=port, local_port=local_port)
    scenario_file["experiment"]["stop_time"] = stop
    path = tmp_path / "device.json"
    path.write_text(json.dumps(scenario_file))
    out = tmp_path / "out"
    status = main(["--fmu-dir", str(fmu_dir), "run", str(path), "--out", str(out), "--no-plots", "--quiet",
                   *options])
    return status, json.loads((out / "summary.json").read_text())


def kernel_drops() -> int:
    """UDP datagrams this machine's kernel dropped for a full receive buffer (RcvbufErrors), so far."""
    lines = [line.split() for line in open("/proc/net/snmp") if line.startswith("Udp:")]
    return int(lines[1][lines[0].index("RcvbufErrors")])


BURST = """
import os, socket, sys, time
port = int(sys.argv[1])
with socket.socket(socket.AF_INET, socket.SOCK_DGRAM) as s:
    for _ in range(1000):  # 100,000 datagrams of 1 to 119 random bytes, in bounded chunks
        for _ in range(100):
            s.sendto(os.urandom(1 + os.urandom(1)[0] % 119), ("127.0.0.1", port))
        time.sleep(0.0005)
"""


class Burst:
    """An observer that, once the bridge is bound (the run has started), has another process send 100,000
    junk datagrams to it (another process, as an attacker is: not this one's interpreter and its lock)."""

    def __init__(self, port: int) -> None:
        self.port, self.sent = port, 100_000

    def on_start(self, sim):
        self.process = subprocess.Popen([sys.executable, "-S", "-c", BURST, str(self.port)])

    def on_step(self, t, y):
        pass

    def on_finish(self, sim, error):
        self.finished_in_time = self.process.poll() == 0  # sent everything while the run was still stepping
        self.process.wait(timeout=60)


def test_a_junk_burst_is_counted_and_changes_nothing(fmu_dir, emulator, keyed):
    from hsi_cosim import scenario

    port = free_port()
    overrides = {"experiment.stop_time": 60.0, "master_arm.device_port": emulator.port, "master_arm.local_port": port}
    clean_run = simulate(scenario.load(SCENARIOS / "device_emulator.json", overrides, fmu_dir))
    burst, dropped_before = Burst(port), kernel_drops()
    attacked = simulate(scenario.load(SCENARIOS / "device_emulator.json", overrides, fmu_dir), extra_observers=[burst])
    device = attacked.summary["device"]["master_arm"]
    assert burst.finished_in_time  # else the run was too short to see the whole burst
    assert not attacked.info.partial and np.array_equal(attacked.values, clean_run.values)
    dropped = kernel_drops() - dropped_before  # datagrams the kernel dropped for a full buffer, never delivered
    assert device["refused"]["foreign"] + dropped == burst.sent == 100_000 and device["late"] == 0
    ratio = attacked.info.wall_time_s / clean_run.info.wall_time_s
    print(f"junk burst: wall {attacked.info.wall_time_s:.2f} s against {clean_run.info.wall_time_s:.2f} s clean "
          f"({ratio:.2f}x); {device['refused']['foreign']:.0f} counted, {dropped} dropped by the kernel")
    assert ratio < 3.0  # the figure is the printed ratio (a loaded CI machine inflates it); this only bounds it


def test_stop_if_link_lost_ends_the_run_with_partial_results(fmu_dir, tmp_path, emulator, keyed):
    timer = threading.Timer(0.3, emulator.close)  # the device dies mid-run
    timer.start()
    status, summary = cli_run(fmu_dir, tmp_path, emulator.port, "--stop-if-link-lost", stop=140.0)
    timer.join()
    device = summary["device"]["master_arm"]
    assert status == 1 and summary["partial"] and "device link was lost" in summary["error"]
    assert device["outages"] == 1 and device["run_stopped_at_s"] == device["first_outage_at_s"] < 140.0
