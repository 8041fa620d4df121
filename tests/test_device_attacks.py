"""The device link under attack, on 127.0.0.1 only, every loop bounded in count and time.

A scripted device (tests/device_peers.py: the test's own socket, so the device's address) answers the
DeviceBridge's handshake and each TORQUE with a genuine state and, around it, what an attacker on the path
could send; a third socket plays a stranger; recordings of earlier runs are replayed into new ones. The
bridge and the emulator must refuse and count each, and the outputs must equal those of a clean run.
"""
import json
import math
import socket
import subprocess
import sys
import threading
import time

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from components.device import (
    KEY_VARIABLE,
    MAX_LINK_TIMEOUT_S,
    STATE,
    TORQUE,
    WELCOME,
    DatagramError,
    Session,
    decode,
    encode,
    hello,
    kind_of,
)
from device_peers import KEY, Q0, Host, ScriptedDevice, free_port
from helpers import PAPER, SCENARIOS
from hsi_cosim.cli import main
from hsi_cosim.studies.emulator import DeviceEmulator
from hsi_cosim.studies.run import simulate

H = 0.005
U_MAX = [400.0] * 3  # scenarios/device_emulator.json's limit for the paper's scaled arm


def run_bridge(slave, device, steps=40, u=(0.0, 0.0, 0.0), during=None, **parameters):
    """Step a DeviceBridge against the device; returns its q_l per step and its final counters."""
    bridge = slave("DeviceBridge")
    bridge.set(**{"device_port": device.port, "timeout": 0.09, "link_timeout": 0.09, **parameters})
    bridge.init(u_l=list(u))
    q = []
    for k in range(steps):
        if during:
            during(k)
        bridge.step(H)
        q.append(bridge.get("q_l"))
    names = ("received", "late", "out_of_order", "future", "invalid", "bad", "forged", "foreign", "other_session",
             "saturated", "link_lost", "outages", "outage_time")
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

    device = ScriptedDevice()

    def spoof(k):  # well formed, of the session even: only the sender gives it away
        if device.session is not None:
            stranger.sendto(device.state(k, (k + 1) * H, [0.5, 0.5, 0.5, 0.0, 0.0, 0.0]), ("127.0.0.1", port))

    try:
        q, counts = run_bridge(slave, device, during=spoof, local_port=port)
    finally:
        device.close()
        stranger.close()
    assert np.array_equal(q, clean(slave)[0]) and counts["foreign"] >= 39 and counts["received"] == 40


def test_a_far_future_sequence_number_does_not_freeze_the_link(slave, keyed):
    device = ScriptedDevice()
    device.around = lambda k, g: [("before", device.state(2**32 - 1, 1e9, [*Q0, 0.0, 0.0, 0.0]))] if k == 3 else []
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
    # a step's drain stops at its state: the last "after" replay is still queued when the run ends
    assert counts["out_of_order"] == 2 * 38 - 1 and counts["received"] == 40
    assert np.array_equal(q, clean(slave)[0])


def test_wrong_key_no_key_other_session_truncated_and_oversized_datagrams_are_refused_by_reason(slave, keyed):
    device = ScriptedDevice()

    def around(k, genuine):
        state, s = [*Q0, 0.0, 0.0, 0.0], device.session
        wrong_key, no_key = (Session.derive(key, s.host_nonce, bytes(16)) for key in (bytes(32), None))
        return [("before", encode(STATE, k, 0.0, state, Session(s.id, wrong_key.key, s.host_nonce))),
                ("before", encode(STATE, k, 0.0, state, Session(s.id, no_key.key, s.host_nonce))),
                ("before", encode(STATE, k, 0.0, state, wrong_key)),  # another session
                ("before", genuine[:40]), ("after", genuine + b"\0" * 8)]

    device.around = around
    try:
        q, counts = run_bridge(slave, device)
    finally:
        device.close()
    assert counts["forged"] == 2 * 40 and counts["other_session"] == 40 and counts["bad"] >= 2 * 39
    assert counts["received"] == 40
    assert np.array_equal(q, clean(slave)[0])


def test_nan_and_out_of_limit_values_are_refused(slave, keyed):
    device = ScriptedDevice()
    device.around = lambda k, genuine: [("before", device.state(k, 0.0, values)) for values in (
        [np.nan, 0.0, 0.0, 0.0, 0.0, 0.0], [0.0, 3.0, 0.0, 0.0, 0.0, 0.0], [0.0, 0.0, 0.0, 0.0, 0.0, 50.0])]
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
    """The device stops answering for 30 steps: no wait runs past the link's deadline, the first TORQUE after it
    is zero, the loop then polls without waiting, and the link comes back with the states."""
    timeout, link_timeout = 0.01, 0.05
    device = ScriptedDevice(silent=range(5, 35))
    try:  # a pause of 1 ms a step, as a paced run has: the device's thread answers meanwhile
        _, counts = run_bridge(slave, device, steps=50, u=(0.3, 0.2, 0.1), during=lambda k: time.sleep(0.001),
                               timeout=timeout, link_timeout=link_timeout)
    finally:
        device.close()
    seqs = {seq: (wall, u) for seq, wall, u in device.torques}
    zero = [seq for seq, (_, u) in sorted(seqs.items()) if np.all(u == 0)]
    # the last valid state answered TORQUE 4; steps of at most `timeout` each, none past the link's deadline
    assert zero and 5 < zero[0] <= 5 + math.ceil(link_timeout / timeout) and np.all(seqs[4][1] == [0.3, 0.2, 0.1])
    assert zero == list(range(zero[0], zero[-1] + 1)) and 35 <= zero[-1] <= 37  # until the states are back
    lost_steps = [seqs[k + 1][0] - seqs[k][0] for k in range(zero[0], 34)]
    # polled, not waited: a loop that waited would take at least `timeout` every lost step; one step of a
    # busy machine may (CI once saw 10.3 ms among steps of 0.5-4 ms), so the median tells, not the maximum
    assert np.median(lost_steps) < timeout / 2 and max(lost_steps) < link_timeout
    print(f"zero torque {1e3 * (seqs[zero[0]][0] - seqs[4][0]):.1f} ms after the last state's TORQUE "
          f"(link_timeout {1e3 * link_timeout:.0f} ms)")
    assert np.all(seqs[49][1] == [0.3, 0.2, 0.1])  # torques resume once states come back
    assert counts["outages"] == 1 and counts["link_lost"] == 0 and counts["outage_time"] > 0


@settings(max_examples=60, deadline=None, suppress_health_check=[HealthCheck.function_scoped_fixture])
@given(st.floats(0.0, 1.0), st.floats(0.0, 1.0))  # the slave fixture is a factory: a new instance per example
def test_every_accepted_timing_reaches_zero_torque_within_the_safe_state_bound(slave, timeout, link_timeout):
    """A bridge accepts timeout and link_timeout only where no wait outlasts the link's deadline and zero torque
    leaves within MAX_LINK_TIMEOUT_S (0.09 s) of the last valid state; any other pair is refused, naming it."""
    bridge = slave("DeviceBridge")
    bridge.set(timeout=timeout, link_timeout=link_timeout)
    accepted = 0.0 < link_timeout <= MAX_LINK_TIMEOUT_S and timeout <= link_timeout
    try:
        bridge.init()
    except FMICallException:
        assert not accepted and any("timeout" in m for m in bridge.messages)
    else:
        assert accepted


def test_a_recording_of_an_earlier_run_replays_into_neither_the_bridge_nor_the_emulator(slave, fmu_dir, keyed):
    """Run 1 is recorded whole (handshake, TORQUEs, STATEs); in run 2 a process without the key replays it to both
    ends: the bridge refuses every recorded STATE as of another session, the emulator the recorded HELLO and
    TORQUEs; run 2 gets every state of its own and equals a clean run."""
    emulator = start_emulator(fmu_dir)
    try:
        recorder = Host(emulator.port)
        recorder.handshake()
        recorded = [recorder.hello_sent] + [recorder.torque(k, k * H, [0.1, 0.1, 0.1], H) for k in range(40)]
        states = [recorder.sock.recv(1024) for _ in range(40)]
        recorder.torque(40, 40 * H, [0.0, 0.0, 0.0], 0.0)  # run 1 ends
        clean_q, clean_counts = run_bridge(slave, emulator_device(emulator), u=(0.1, 0.1, 0.1))
        replayer = Host(emulator.port, key=None)  # no key: only the recording

        def replay(k):
            replayer.sock.sendto(recorded[k % len(recorded)], replayer.device)

        device = emulator_device(emulator)
        refused_before = emulator.refused["session"]
        q, counts = run_bridge(slave, device, u=(0.1, 0.1, 0.1), during=replay)
        assert np.array_equal(q, clean_q) and counts == clean_counts and counts["received"] == 40
        assert emulator.refused["session"] - refused_before == 40 and emulator.runs == 3
        replayer.close()
        recorder.close()
    finally:
        emulator.close()
    scripted = ScriptedDevice()  # the recorded STATEs, sent from the device's own address: another session
    scripted.around = lambda k, genuine: [("before", states[k])]
    try:
        q, counts = run_bridge(slave, scripted)
    finally:
        scripted.close()
    assert counts["other_session"] == 40 and counts["received"] == 40 and counts["forged"] == 0


def test_a_flood_of_forged_states_from_the_devices_address_is_refused_cheaply_and_changes_nothing(slave, keyed):
    """200 datagrams a step from the device's own address with the session's id (as a sniffer sees it) and a
    wrong MAC: all counted as forged, every genuine state still accepted, the outputs those of a clean run."""
    device = ScriptedDevice()

    def around(k, genuine):
        fake = Session(device.session.id, bytes(32), device.session.host_nonce)
        return [("before", encode(STATE, k, 0.0, [*Q0, 0.0, 0.0, 0.0], fake))] * 200

    device.around = around
    try:
        q, counts = run_bridge(slave, device)
    finally:
        device.close()
    assert counts["forged"] == 200 * 40 and counts["received"] == 40 and counts["late"] == 0
    assert np.array_equal(q, clean(slave)[0])


def test_the_reference_device_side_serves_only_the_session_it_completed_and_its_watchdog_counts_valid_torques():
    """examples/device_side.py driven datagram by datagram: junk every 50 ms never keeps its watchdog from
    zeroing the torque; replayed, reordered and foreign-port TORQUEs are not applied; a recorded HELLO gets no
    session; a new host takes over only through its handshake."""
    import importlib.util
    import socket

    from helpers import ROOT

    spec = importlib.util.spec_from_file_location("device_side", ROOT / "examples" / "device_side.py")
    side = importlib.util.module_from_spec(spec)
    spec.loader.exec_module(side)
    applied = []
    side.apply_torque = applied.append
    side.time.sleep = lambda s: None
    sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
    sock.bind(("127.0.0.1", 0))
    device = side.Device(sock, KEY, "127.0.0.1")
    host, other_port = Host(sock.getsockname()[1]), Host(sock.getsockname()[1])
    sender = ("127.0.0.1", host.sock.getsockname()[1])
    device.handle(host_hello := hello(KEY, host.nonce), sender)
    welcome = decode(host.sock.recv(1024), WELCOME, KEY, bound_to=host.nonce)
    host.session = Session.derive(KEY, host.nonce, welcome.session)
    first = encode(TORQUE, 0, 0.0, [5.0, -5.0, float("nan"), H], host.session)
    device.handle(first, sender)
    assert applied == [[0.88, -0.44, 0.0]] and host.state().seq == 0  # saturated, NaN to 0, answered
    for raw, frm in [(first, sender), (encode(TORQUE, 1, H, [0.1, 0.1, 0.1, H], host.session),
                                       ("127.0.0.1", other_port.sock.getsockname()[1])),
                     (encode(TORQUE, 1, H, [0.1, 0.1, 0.1, H], Session.derive(KEY, host.nonce, bytes(16))), sender),
                     (b"x", sender), (host_hello, sender)]:
        device.handle(raw, frm)  # a replay, another port, another session, junk, a recorded HELLO
    assert len(applied) == 1
    device.last_valid -= side.TIMEOUT  # no valid TORQUE for TIMEOUT, junk meanwhile: zero torque
    device.handle(b"y", sender)
    assert device.watchdog() == side.TIMEOUT and applied[-1] == [0.0, 0.0, 0.0] and device.limp
    device.handle(encode(TORQUE, 2, 2 * H, [0.1, 0.2, 0.3, H], host.session), sender)
    assert applied[-1] == [0.1, 0.2, 0.3] and not device.limp
    second = Host(sock.getsockname()[1])
    second_sender = ("127.0.0.1", second.sock.getsockname()[1])
    device.handle(hello(KEY, second.nonce), second_sender)
    answer = decode(second.sock.recv(1024), WELCOME, KEY, bound_to=second.nonce)
    second.session = Session.derive(KEY, second.nonce, answer.session)
    device.handle(encode(TORQUE, 0, 0.0, [0.2, 0.2, 0.2, H], second.session), second_sender)
    device.handle(encode(TORQUE, 3, 3 * H, [0.3, 0.3, 0.3, H], host.session), sender)  # the old session: over
    assert applied[-1] == [0.2, 0.2, 0.2] and second.state().seq == 0
    for h in (host, other_port, second):
        h.close()
    sock.close()


def test_a_link_outside_loopback_needs_a_key(slave, monkeypatch):
    monkeypatch.delenv(KEY_VARIABLE, raising=False)
    bridge = slave("DeviceBridge")
    bridge.set(device_host="192.0.2.1")  # TEST-NET-1: never reached, the bridge refuses before any send
    with pytest.raises(FMICallException):
        bridge.init()
    assert any("outside loopback" in m and "key" in m for m in bridge.messages)


@settings(max_examples=400, deadline=None)
@given(st.binary(max_size=200), st.sampled_from([TORQUE, STATE]), st.binary(min_size=16, max_size=16),
       st.one_of(st.none(), st.binary(min_size=16, max_size=64)))
def test_decode_of_arbitrary_bytes_refuses_or_decodes(data, kind, nonce, key):
    session = Session.derive(key, nonce, nonce)
    try:
        d = decode(data, kind, session.key, session.id)
    except DatagramError as exc:
        assert exc.reason in ("format", "session", "forged")
    else:
        assert d.kind == kind and encode(kind, d.seq, d.time, d.values, session) == data
    try:
        kind_of(data)
    except DatagramError as exc:
        assert exc.reason == "format"


# ---- against the emulator ----------------------------------------------------------------------------------------

def start_emulator(fmu_dir) -> DeviceEmulator:
    """The emulator on a free port, serving in a thread until closed."""
    from hsi_cosim import scenario

    emu = DeviceEmulator(scenario.load(PAPER, None, fmu_dir), 0, u_max=U_MAX, key=KEY)
    threading.Thread(target=emu.serve, daemon=True).start()
    return emu


def emulator_device(emu: DeviceEmulator):
    """The emulator as run_bridge's device (its port)."""
    return type("EmulatorPort", (), {"port": emu.port, "close": lambda self: None})()


@pytest.fixture
def emulator(fmu_dir):
    emu = start_emulator(fmu_dir)
    yield emu
    emu.close()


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
    floods = attacked.summary["device_floods"]  # reported as an attack on the link, not as a slow machine
    assert floods and floods[0]["rate_per_s"] > 100 and "master_arm" in floods[0]["refused"]
    assert "device_floods" not in clean_run.summary


def test_stop_if_link_lost_ends_the_run_with_partial_results(fmu_dir, tmp_path, emulator, keyed):
    timer = threading.Timer(0.3, emulator.close)  # the device dies mid-run
    timer.start()
    status, summary = cli_run(fmu_dir, tmp_path, emulator.port, "--stop-if-link-lost", stop=140.0)
    timer.join()
    device = summary["device"]["master_arm"]
    assert status == 1 and summary["partial"] and "device link was lost" in summary["error"]
    assert device["outages"] == 1 and device["run_stopped_at_s"] == device["first_outage_at_s"] < 140.0
