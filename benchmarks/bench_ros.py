"""The ROS 2 bridge's costs: a lockstep step against the swarm's size, the round trip, the paper run over DDS.

    python benchmarks/bench_ros.py [--robots 8,32,128,200] [--steps N] [--stop-time S] [--trials N]
                                   [--part step,system,loss] [--fmu-dir DIR]

1. ``step``: a RosSwarm FMU (FMI 2.0, through FMPy) in lockstep with `hsi-cosim ros-swarm` in another process,
   for each robot count n (and n = 1: the round trip of one command and one state): wall time and this
   thread's CPU time per doStep over --steps steps (after 50 untimed), u_r changing every step.
2. ``system``: scenarios/ros_swarm.json (the paper's system with RosSwarm) for --stop-time s at the 1 ms and
   5 ms steps with its simulator, and scenarios/paper.json alike: wall time, real-time factor, and the
   largest difference of every recorded signal over its range.
3. ``loss``: the safe state. A free-running RosSwarm run (`hsi-cosim live`, link_timeout 0.1 s) against the
   simulator at 500 Hz; the simulator is killed mid-run, and a subscriber of robot 1's commands (what a robot
   sees) gives the wall time from the kill to the first zero command, over --trials kills (median, worst).
Each part prints the load average first; the simulator shares this machine's cores.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import tempfile
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]
ROS_SWARM = ROOT / "scenarios" / "ros_swarm.json"
PAPER = ROOT / "scenarios" / "paper.json"
DOMAIN = 210  # not the default 0: no robot of anyone's hears the benchmark


def scenario_for(n: int, folder: Path, stop: float, step: float) -> Path:
    raw = json.loads(ROS_SWARM.read_text())
    raw["experiment"].update(stop_time=stop, step=step)
    swarm = raw["instances"]["swarm"]
    swarm["parameters"]["domain_id"] = DOMAIN
    if n != 8:
        for name in ("swarm", "swarm_ctrl"):
            raw["instances"][name]["structure"]["robots"] = n
        del swarm["parameters"]["q_r_0"]  # the FMU's default grid for n robots
    path = folder / f"ros_{n}_{step:g}.json"
    path.write_text(json.dumps(raw))
    return path


def swarm_only(n: int, folder: Path) -> Path:
    """A scenario of the RosSwarm instance alone, n robots: what the simulator serves."""
    raw = json.loads(ROS_SWARM.read_text())
    swarm = raw["instances"]["swarm"]
    swarm["structure"]["robots"] = n
    swarm["parameters"]["domain_id"] = DOMAIN
    del swarm["parameters"]["q_r_0"]
    path = folder / f"swarm_{n}.json"
    path.write_text(json.dumps({"name": f"swarm_{n}", "instances": {"swarm": swarm}, "connections": [],
                                "experiment": raw["experiment"]}))
    return path


def simulator(path: Path, fmu_dir: str) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "hsi_cosim.cli", "--fmu-dir", fmu_dir, "ros-swarm", str(path)],
                            stdout=subprocess.PIPE, text=True)
    assert "hsi-cosim ros-swarm:" in proc.stdout.readline()
    return proc


def step_cost(n: int, folder: Path, fmu_dir: str, steps: int) -> tuple[float, float]:
    """(wall, CPU) microseconds per lockstep doStep of a RosSwarm FMU of n robots."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from fmu_build import build_fmu

    path = swarm_only(n, folder)
    fmu = build_fmu("RosSwarm", fmu_dir, structure={"robots": n, "dims": 2})
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    sim = simulator(path, fmu_dir)
    unzipped = extract(str(fmu))
    slave = FMU2Slave(guid=md.guid, unzipDirectory=unzipped, modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName="swarm")
    try:
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        slave.setReal([vr["domain_id"], vr["lockstep"], vr["connect_timeout"]], [DOMAIN, 1.0, 10.0])
        slave.exitInitializationMode()
        u = [vr[f"u_r[{k + 1}]"] for k in range(2 * n)]
        h, t = 1e-3, 0.0
        wall = cpu = 0.0
        for k in range(50 + steps):
            slave.setReal(u, [0.1 * np.sin(k * 1e-3)] * len(u))
            a, b = time.perf_counter(), time.thread_time()
            slave.doStep(t, h)
            if k >= 50:
                wall += time.perf_counter() - a
                cpu += time.thread_time() - b
            t += h
        slave.terminate()
    finally:
        slave.freeInstance()
        sim.terminate()
        sim.wait()
    return wall / steps * 1e6, cpu / steps * 1e6


def run(path: Path, fmu_dir: str, out: Path) -> tuple[float, np.ndarray, list[str]]:
    from hsi_cosim import scenario
    from hsi_cosim.studies.run import simulate

    sc = scenario.load(path, None, fmu_dir)
    a = time.perf_counter()
    result = simulate(sc)
    wall = time.perf_counter() - a
    assert not result.info.error, result.info.error
    return wall, result.values, result.columns


def system(folder: Path, fmu_dir: str, stop: float) -> None:
    print(f"{'step':>6} {'ros wall s':>10} {'ros RTF':>8} {'paper RTF':>9} {'largest diff / range':>21}")
    for step in (1e-3, 5e-3):
        ros = scenario_for(8, folder, stop, step)
        raw = json.loads(PAPER.read_text())
        raw["experiment"].update(stop_time=stop, step=step)
        paper = folder / f"paper_{step:g}.json"
        paper.write_text(json.dumps(raw))
        sim = simulator(ros, fmu_dir)
        try:
            w_ros, v_ros, c_ros = run(ros, fmu_dir, folder)
        finally:
            sim.terminate()
            sim.wait()
        w_paper, v_paper, c_paper = run(paper, fmu_dir, folder)
        pick = [c_ros.index(c) for c in c_paper]
        span = np.ptp(v_paper, axis=0)
        diff = np.abs(v_ros[:, pick] - v_paper)
        rel = np.max(np.where(span > 0, diff / np.where(span > 0, span, 1.0), diff))
        print(f"{step * 1e3:4.0f}ms {w_ros:10.2f} {stop / w_ros:8.2f} {stop / w_paper:9.2f} {rel:21.3g}", flush=True)


def time_to_zero(recorder, server: subprocess.Popen, live: subprocess.Popen, driving: int) -> float:
    """Kill ``server`` once ``recorder`` holds ``driving`` messages that are not zero; the wall time from the kill
    to the first zero one (the run ``live`` ends meanwhile)."""
    try:
        while sum(any(v) for _, v in recorder.got) < driving:
            assert live.poll() is None, "the run ended before the kill"
            time.sleep(0.01)
        server.kill()
        killed = time.monotonic()
        live.wait(timeout=60)
    finally:
        server.wait()
        recorder.close()
    return next(t for t, v in recorder.got if t > killed and not any(v)) - killed


def report(delays: list[float], what: str) -> None:
    delays = sorted(delays)
    print(f"{what}, {len(delays)} kills: median {delays[len(delays) // 2] * 1e3:.1f} ms, worst "
          f"{delays[-1] * 1e3:.1f} ms")


def loss(folder: Path, fmu_dir: str, trials: int) -> None:
    sys.path.insert(0, str(ROOT / "tests"))
    from test_ros2 import CommandRecorder, write_scenario

    delays = []
    for k in range(trials):
        path = write_scenario(folder, 4.0, DOMAIN + 1 + k, lockstep=0, link_timeout=0.1)
        recorder = CommandRecorder(DOMAIN + 1 + k)
        sim = subprocess.Popen([sys.executable, "-m", "hsi_cosim.cli", "--fmu-dir", fmu_dir, "ros-swarm", str(path),
                                "--rate", "500"], stdout=subprocess.PIPE, text=True)
        assert "hsi-cosim ros-swarm:" in sim.stdout.readline()
        live = subprocess.Popen([sys.executable, "-m", "hsi_cosim.cli", "--fmu-dir", fmu_dir, "live", str(path),
                                 "--out", str(folder / f"loss_{k}"), "--quiet", "--no-plots"],
                                stderr=subprocess.DEVNULL)
        delays.append(time_to_zero(recorder, sim, live, 1000))
    report(delays, "zero commands after the robots fell silent (link_timeout 0.1 s, step 1 ms)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--robots", default="8,32,128,200")
    ap.add_argument("--steps", type=int, default=2000)
    ap.add_argument("--stop-time", type=float, default=140.0)
    ap.add_argument("--part", default="step,system,loss")
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--fmu-dir", default=os.environ.get("HSI_COSIM_FMU_DIR") or tempfile.mkdtemp(prefix="bench_ros_"))
    args = ap.parse_args()
    parts = set(args.part.split(","))
    with tempfile.TemporaryDirectory() as tmp:
        folder = Path(tmp)
        if "step" in parts:
            print(f"load average {os.getloadavg()[0]:.2f}; lockstep doStep of RosSwarm (FMPy) with hsi-cosim ros-swarm")
            print(f"{'robots':>6} {'wall us/step':>12} {'CPU us/step':>11} {'us/robot':>9}")
            for n in [1, *map(int, args.robots.split(","))]:
                wall, cpu = step_cost(n, folder, args.fmu_dir, args.steps)
                print(f"{n:6d} {wall:12.0f} {cpu:11.0f} {wall / n:9.1f}", flush=True)
        if "system" in parts:
            print(f"load average {os.getloadavg()[0]:.2f}; {args.stop_time:g} s of the paper run, RosSwarm in lockstep "
                  "against SwarmPlant")
            system(folder, args.fmu_dir, args.stop_time)
        if "loss" in parts:
            print(f"load average {os.getloadavg()[0]:.2f}; the safe state when the simulator dies")
            loss(folder, args.fmu_dir, args.trials)


if __name__ == "__main__":
    main()
