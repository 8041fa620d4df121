"""The ROS 2 bridge (docs/ros2.md): RosSwarm against `hsi-cosim ros-swarm` in lockstep (the paper run again) and
free running (the link lost when the simulator dies, an interrupt), against a simulator on Fast DDS; the robot
count it refuses. The wire format: test_ros2_wire.py."""
import csv
import json
import re
import signal
import subprocess
import sys
import threading
import time
from collections.abc import Callable
from pathlib import Path

import numpy as np
import pytest

from helpers import build_fastdds
from hsi_cosim import scenario
from hsi_cosim.studies.run import simulate

pytest.importorskip("cyclonedds", reason="the ROS 2 bridge needs cyclonedds (pip install 'hsi-cosim[ros]')")

from components.ros2 import link, robots  # noqa: E402

ROOT = Path(__file__).resolve().parents[1]
ROS_SWARM = ROOT / "scenarios" / "ros_swarm.json"
PAPER = ROOT / "scenarios" / "paper.json"


def write_scenario(folder: Path, stop: float, domain_id: int, robots_n: int = 8, record: tuple[str, ...] = (),
                   **parameters: object) -> Path:
    """scenarios/ros_swarm.json on its own DDS domain (no test hears another's), for ``stop`` s."""
    raw = json.loads(ROS_SWARM.read_text())
    raw["experiment"]["stop_time"] = stop
    swarm = raw["instances"]["swarm"]
    swarm["parameters"].update(domain_id=domain_id, **parameters)
    if robots_n != 8:
        for name in ("swarm", "swarm_ctrl"):
            raw["instances"][name]["structure"]["robots"] = robots_n
        swarm["parameters"]["q_r_0"] = swarm["parameters"]["q_r_0"][:2 * robots_n]
    raw["record"] += list(record)
    path = folder / f"ros_{domain_id}_{robots_n}.json"
    path.write_text(json.dumps(raw))
    return path


class Simulator:
    """`hsi-cosim ros-swarm` in a process of its own, started and ready (its first line printed)."""

    def __init__(self, path: Path, fmu_dir: Path, *args: str) -> None:
        self.proc = subprocess.Popen([sys.executable, "-m", "hsi_cosim.cli", "--fmu-dir", str(fmu_dir), "ros-swarm",
                                      str(path), *args], stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True)
        self.ready = self.proc.stdout.readline()
        assert "hsi-cosim ros-swarm:" in self.ready, self.proc.stderr.read()

    def __enter__(self) -> "Simulator":
        return self

    def __exit__(self, *exc: object) -> None:
        if self.proc.poll() is None:
            self.proc.send_signal(signal.SIGINT)
        self.out, self.err = self.proc.communicate(timeout=30)


def test_lockstep_with_the_simulator_is_the_paper_run_and_it_serves_one_run_after_another(fmu_dir, tmp_path):
    path = write_scenario(tmp_path, 1.0, 201)
    sc = scenario.load(path, None, fmu_dir)
    with Simulator(path, fmu_dir) as sim:
        first, second = simulate(sc), simulate(sc)
    paper = simulate(scenario.load(PAPER, {"experiment.stop_time": 1.0}, fmu_dir))
    shared = [c for c in paper.columns if c in first.columns]
    assert len(shared) == len(paper.columns)
    pick = [first.columns.index(c) for c in shared]
    for run in (first, second):
        assert not run.info.error and np.array_equal(run.values[:, pick], paper.values)  # bit for bit
    saturated = first.values[:, first.columns.index("swarm.saturated")]
    assert saturated[-1] == 0.0
    assert "2 runs, 2000 steps, 0 late" in sim.out, sim.out


def test_velocity_commands_are_met_exactly_so_the_run_is_the_force_commanded_one(fmu_dir, tmp_path):
    """With Twist commands the robots are driven by velocity: what (3)-(4) reaches at the step's end, which the
    simulator meets with the force that reaches it, so the run is the Wrench run to rounding."""
    forces = write_scenario(tmp_path, 0.5, 206)
    velocities = write_scenario(tmp_path, 0.5, 207, command="twist", v_max=1e3)
    runs = []
    for path in (forces, velocities):
        with Simulator(path, fmu_dir):
            runs.append(simulate(scenario.load(path, None, fmu_dir)))
    a, b = runs
    assert a.columns == b.columns and not a.info.error and not b.info.error
    span = np.ptp(a.values, axis=0)
    moving = span > 0
    assert np.max(np.abs(a.values - b.values)[:, moving] / span[moving]) < 1e-9
    assert b.values[-1, b.columns.index("swarm.saturated")] == 0.0


def test_pose_and_twist_states_are_paired_by_stamp_and_give_the_paper_run(fmu_dir, tmp_path):
    path = write_scenario(tmp_path, 0.5, 209, state="pose")
    with Simulator(path, fmu_dir):
        run = simulate(scenario.load(path, None, fmu_dir))
    paper = simulate(scenario.load(PAPER, {"experiment.stop_time": 0.5}, fmu_dir))
    pick = [run.columns.index(c) for c in paper.columns]
    assert not run.info.error and np.array_equal(run.values[:, pick], paper.values)


def test_poses_alone_give_velocities_that_lag_by_the_filters_time_constant(fmu_dir, tmp_path):
    """pose_only: dq_r from the poses' differences through a first-order low-pass of 20 Hz. Its lag on a
    velocity of bounded rate is at most tau max|ddq| (tau = 1 / (2 pi 20 Hz) = 8 ms), which bounds the error
    against the paper run, where the plant's own velocities are read."""
    path = write_scenario(tmp_path, 0.5, 225, state="pose_only", dq_cutoff=20.0)
    with Simulator(path, fmu_dir):
        run = simulate(scenario.load(path, None, fmu_dir))
    paper = simulate(scenario.load(PAPER, {"experiment.stop_time": 0.5}, fmu_dir))
    cols = [c for c in paper.columns if c.startswith("swarm.dq_r[")]
    ours, theirs = (r.values[:, [r.columns.index(c) for c in cols]] for r in (run, paper))
    ddq = np.diff(theirs, axis=0) / np.diff(paper.times)[:, None]
    error = np.max(np.abs(ours - theirs))
    assert not run.info.error and 0.0 < error <= np.max(np.abs(ddq)) / (2 * np.pi * 20.0), error


class TopicRecorder:
    """A subscriber of its own to one topic (what a robot or a device would see): the vector ``pick`` reads of
    each sample, with its arrival time."""

    def __init__(self, domain_id: int, topic: str, ros_type: str, pick: Callable[[list], list[float]]) -> None:
        self.link = link.Link(domain_id, "", print)
        self.reader = self.link.reader(topic, ros_type)
        self.wait = self.link.waitset([self.reader])
        self.pick = pick
        self.got: list[tuple[float, list[float]]] = []
        self.stop = threading.Event()
        self.thread = threading.Thread(target=self._run, daemon=True)
        self.thread.start()

    def _run(self) -> None:
        while not self.stop.is_set():
            self.wait(0.05)
            for values in self.reader.take(64):
                self.got.append((time.monotonic(), self.pick(values)))

    def wait_for(self, n: int, timeout: float = 120.0) -> None:
        deadline = time.monotonic() + timeout
        while len(self.got) < n and time.monotonic() < deadline:
            time.sleep(0.01)
        assert len(self.got) >= n, f"{len(self.got)} commands in {timeout} s"

    def close(self) -> None:
        self.stop.set()
        self.thread.join()
        self.link.close()


class CommandRecorder(TopicRecorder):
    """Robot 1's force commands."""

    def __init__(self, domain_id: int) -> None:
        super().__init__(domain_id, "robot_1/force", "geometry_msgs/msg/Wrench",
                         robots.Incoming(robots.COMMANDS["wrench"], 2).vector)


def test_a_simulator_that_dies_in_lockstep_ends_the_run_naming_the_robot(fmu_dir, tmp_path):
    path = write_scenario(tmp_path, 60.0, 202, timeout=0.3)
    out = tmp_path / "out"
    recorder = CommandRecorder(202)
    try:
        with Simulator(path, fmu_dir) as sim:
            run = subprocess.Popen([sys.executable, "-m", "hsi_cosim.cli", "--fmu-dir", str(fmu_dir), "run",
                                    str(path), "--out", str(out), "--quiet", "--no-plots"], stderr=subprocess.PIPE,
                                   text=True)
            recorder.wait_for(300)  # 0.3 s of the run stepped in lockstep
            sim.proc.kill()
            killed = time.monotonic()
            _, err = run.communicate(timeout=60)
    finally:
        recorder.close()
    assert run.returncode == 1 and time.monotonic() - killed < 10.0, err
    # the first robot still silent: the kill may come between two robots' states of a step
    assert "instance 'swarm' failed at t = " in err, err
    assert re.search(r"from robot (\d) \(robot_\1/odom\) within timeout = 0\.3 s", err), err
    assert "Zero commands sent to every robot" in err, err
    assert (out / "results.csv").read_text().count("\n") > 2  # the results up to the failure are kept


def test_a_simulator_serving_fewer_robots_is_refused_in_one_line(fmu_dir, tmp_path, capsys):
    from hsi_cosim.cli import main

    smaller = write_scenario(tmp_path, 1.0, 203, robots_n=4)
    path = write_scenario(tmp_path, 1.0, 203, connect_timeout=2.0)  # how long a partial match is waited for
    with Simulator(smaller, fmu_dir):
        assert main(["--fmu-dir", str(fmu_dir), "run", str(path), "--out", str(tmp_path / "out"), "--quiet"]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1
    assert err.endswith("instances.swarm.parameters.robots: refused by the FMU: the peers serve 4 robots, not 8 "
                        "(robot_5/odom has no publisher)"), err
    assert not (tmp_path / "out").exists()


def test_free_running_the_link_is_lost_when_the_robots_fall_silent_and_every_robot_gets_zero(fmu_dir, tmp_path):
    link_timeout, step = 0.1, 0.001
    path = write_scenario(tmp_path, 2.5, 204, record=("swarm.link_lost", "swarm.outages", "swarm.late"),
                          lockstep=0, link_timeout=link_timeout)
    out = tmp_path / "out"
    recorder = CommandRecorder(204)
    try:
        with Simulator(path, fmu_dir, "--rate", "500") as sim:
            live = subprocess.Popen([sys.executable, "-m", "hsi_cosim.cli", "--fmu-dir", str(fmu_dir), "live",
                                     str(path), "--out", str(out), "--no-plots"], stdout=subprocess.PIPE,
                                    stderr=subprocess.PIPE, text=True)
            recorder.wait_for(500)
            sim.proc.kill()
            killed = time.monotonic()
            printed, err = live.communicate(timeout=60)
    finally:
        recorder.close()
    assert live.returncode == 0, err
    moving = [t for t, v in recorder.got if any(v)]
    zero = [t for t, v in recorder.got if t > killed and not any(v)]
    assert moving and zero and max(moving) < zero[0]  # once zero, zero until the run's end
    assert zero[0] - killed <= link_timeout + step + 0.05, zero[0] - killed  # 50 ms for this machine's scheduling
    assert all(not any(v) for t, v in recorder.got if t >= zero[0])
    with open(out / "results.csv") as f:
        header, *rows = list(csv.reader(f))
    last = dict(zip(header, map(float, rows[-1])))
    assert last["swarm.link_lost"] == 1.0 and last["swarm.outages"] == 1.0
    assert "ROS 2 link of swarm lost at t = " in err and "(zero commands sent)" in err, err
    assert json.loads((out / "summary.json").read_text())["ros"]["swarm"]["outages"] == 1.0


@pytest.fixture(scope="module")
def fastdds_peer(tmp_path_factory) -> Path:
    """The Fast DDS robot simulator, compiled here."""
    return build_fastdds("fastdds_peer.cpp", tmp_path_factory.getbasetemp())


def test_the_loop_closes_through_a_fast_dds_peer_that_decodes_our_commands(fmu_dir, tmp_path, fastdds_peer):
    """RosSwarm against a robot simulator on eProsima Fast DDS and Fast CDR: it decodes the commands the swarm
    controller sent, and the run holds the states it encoded, bit for bit both ways."""
    step, stop = 0.001, 0.3
    path = write_scenario(tmp_path, stop, 205, record=("swarm_ctrl.u_r",), connect_timeout=20.0)
    raw = json.loads(path.read_text())
    raw["experiment"]["output_interval"] = step
    path.write_text(json.dumps(raw))
    q0 = raw["instances"]["swarm"]["parameters"]["q_r_0"]
    log = tmp_path / "peer.txt"  # a file, not a pipe: a full pipe would stall the peer mid-run
    with open(log, "w") as out:
        peer = subprocess.Popen([str(fastdds_peer), "205", "8", "2", "1", *map(str, q0)], stdout=out,
                                stderr=subprocess.PIPE, text=True)
    try:
        deadline = time.monotonic() + 30
        while not log.read_text().startswith("ready\n") and peer.poll() is None and time.monotonic() < deadline:
            time.sleep(0.01)
        assert log.read_text().startswith("ready\n"), peer.stderr.read()
        result = simulate(scenario.load(path, None, fmu_dir))
    finally:
        peer.kill()
        peer.communicate(timeout=30)
    printed = log.read_text().split("\n", 1)[1]
    assert not result.info.error, result.info.error
    commands, states = {}, {}
    for line in printed.splitlines():
        kind, ns, robot, *values = line.split()
        (commands if kind == "command" else states)[int(ns), int(robot)] = [float(v) for v in values]
    times = result.times
    steps = len(times)
    assert steps == round(stop / step) + 1
    u_r = result.values[:, [result.columns.index(f"swarm_ctrl.u_r[{k}]") for k in range(1, 17)]]
    q_r = result.values[:, [result.columns.index(f"swarm.q_r[{k}]") for k in range(1, 17)]]
    for k in range(steps):
        t_ns = round(times[k] * 1e9)
        for i in range(8):
            x, y, _, _ = states[t_ns, i + 1]
            assert [x, y] == q_r[k, 2 * i:2 * i + 2].tolist(), (k, i)  # what Fast CDR encoded, we hold
            if k + 1 < steps:  # the step from t_k: the forces of t_k, decoded by Fast CDR
                assert commands[round(times[k + 1] * 1e9), i + 1] == u_r[k, 2 * i:2 * i + 2].tolist(), (k, i)
    assert np.ptp(u_r) > 1.0  # the controller moved the robots


def test_an_interrupted_run_leaves_every_robot_a_zero_command(fmu_dir, tmp_path):
    path = write_scenario(tmp_path, 30.0, 208, lockstep=0)
    recorder = CommandRecorder(208)
    try:
        with Simulator(path, fmu_dir, "--rate", "500"):
            live = subprocess.Popen([sys.executable, "-m", "hsi_cosim.cli", "--fmu-dir", str(fmu_dir), "live",
                                     str(path), "--out", str(tmp_path / "out"), "--quiet", "--no-plots"],
                                    stderr=subprocess.PIPE, text=True)
            recorder.wait_for(500)
            live.send_signal(signal.SIGINT)
            _, err = live.communicate(timeout=60)
            time.sleep(0.2)  # the last command's way to the subscriber
    finally:
        recorder.close()
    assert live.returncode == 130, err
    assert any(any(v) for _, v in recorder.got) and not any(recorder.got[-1][1]), recorder.got[-3:]
