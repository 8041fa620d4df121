"""The haptic device over ROS 2: a RosDevice step's cost, and the safe state when the device falls silent.

    python benchmarks/bench_ros_device.py [--steps N] [--trials N] [--part step,loss] [--fmu-dir DIR]

1. ``step``: a RosDevice FMU (FMI 2.0, through FMPy) against `hsi-cosim device-emulator --ros` (1000 joint
   states a second, another process): wall time and this thread's CPU time per doStep over --steps steps
   (after 50 untimed) at the 1 ms step, paced by sleeping out each millisecond, u_l changing every step.
2. ``loss``: scenarios/ros_device.json run live (`hsi-cosim live`, link_timeout 50 ms, 5 ms steps) against
   the emulator; the emulator is killed mid-run, and a subscriber of the force topic of our own (what the
   driver sees) gives the wall time from the kill to the first zero force, over --trials kills.
Each part prints the load average first; the emulator shares this machine's cores.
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
ROS_DEVICE = ROOT / "scenarios" / "ros_device.json"
PAPER = ROOT / "scenarios" / "paper.json"
DOMAIN = 227  # not the default 0: no device of anyone's hears the benchmark (the loss trials: 228-232)


def emulator(fmu_dir: str, domain: int) -> subprocess.Popen:
    proc = subprocess.Popen([sys.executable, "-m", "hsi_cosim.cli", "--fmu-dir", fmu_dir, "device-emulator",
                             str(PAPER), "--ros", "--u-max", "400,400,400", "--domain-id", str(domain)],
                            stdout=subprocess.PIPE, text=True)
    assert "hsi-cosim device-emulator:" in proc.stdout.readline()
    return proc


def step_cost(fmu_dir: str, steps: int) -> tuple[float, float, float]:
    """(wall, CPU) microseconds per doStep of a RosDevice FMU, and the states it accepted per step."""
    from fmpy import extract, read_model_description
    from fmpy.fmi2 import FMU2Slave

    from fmu_build import build_fmu

    fmu = build_fmu("RosDevice", fmu_dir)
    md = read_model_description(str(fmu))
    vr = {v.name: v.valueReference for v in md.modelVariables}
    emu = emulator(fmu_dir, DOMAIN)
    slave = FMU2Slave(guid=md.guid, unzipDirectory=extract(str(fmu)), modelIdentifier=md.coSimulation.modelIdentifier,
                      instanceName="master_arm")
    try:
        slave.instantiate()
        slave.setupExperiment(startTime=0.0)
        slave.enterInitializationMode()
        names = ["domain_id", "connect_timeout", "f_max", *(f"u_max[{k}]" for k in (1, 2, 3))]
        slave.setReal([vr[n] for n in names], [DOMAIN, 10.0, 100.0, 400.0, 400.0, 400.0])
        slave.exitInitializationMode()
        u = [vr[f"u_l[{k}]"] for k in (1, 2, 3)]
        h, t = 1e-3, 0.0
        wall = cpu = 0.0
        start = time.monotonic()
        for k in range(50 + steps):
            slave.setReal(u, [20.0 * np.sin(k * 1e-3), -10.0, 5.0])
            a, b = time.perf_counter(), time.thread_time()
            slave.doStep(t, h)
            if k == 49:
                before = slave.getReal([vr["received"]])[0]
            if k >= 50:
                wall += time.perf_counter() - a
                cpu += time.thread_time() - b
            t += h
            time.sleep(max(0.0, start + (k + 1) * h - time.monotonic()))
        received = slave.getReal([vr["received"]])[0] - before
        slave.terminate()
    finally:
        slave.freeInstance()
        emu.terminate()
        emu.wait()
    return wall / steps * 1e6, cpu / steps * 1e6, received / steps


def loss(folder: Path, fmu_dir: str, trials: int) -> None:
    sys.path.insert(0, str(ROOT / "tests"))
    from bench_ros import report, time_to_zero
    from test_ros2 import TopicRecorder

    from components.ros2 import haptic

    delays = []
    for k in range(trials):
        domain = DOMAIN + 1 + k % 5  # the trials run one after another
        raw = json.loads(ROS_DEVICE.read_text())
        raw["experiment"]["stop_time"] = 4.0
        raw["instances"]["master_arm"]["parameters"]["domain_id"] = domain
        path = folder / f"ros_device_{domain}.json"
        path.write_text(json.dumps(raw))
        recorder = TopicRecorder(domain, "phantom/force_feedback", haptic.OMNI_FEEDBACK, lambda v: v[:3])
        emu = emulator(fmu_dir, domain)
        live = subprocess.Popen([sys.executable, "-m", "hsi_cosim.cli", "--fmu-dir", fmu_dir, "live", str(path),
                                 "--out", str(folder / f"loss_{k}"), "--quiet", "--no-plots"],
                                stderr=subprocess.DEVNULL)
        delays.append(time_to_zero(recorder, emu, live, 300))  # 1.5 s of the run driving the device
    report(delays, "zero force after the device fell silent (link_timeout 50 ms, step 5 ms)")


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.split("\n")[0])
    ap.add_argument("--steps", type=int, default=3000)
    ap.add_argument("--part", default="step,loss")
    ap.add_argument("--trials", type=int, default=5)
    ap.add_argument("--fmu-dir", default=os.environ.get("HSI_COSIM_FMU_DIR") or tempfile.mkdtemp(prefix="bench_rd_"))
    args = ap.parse_args()
    parts = set(args.part.split(","))
    with tempfile.TemporaryDirectory() as tmp:
        if "step" in parts:
            print(f"load average {os.getloadavg()[0]:.2f}; RosDevice doStep (FMPy) against device-emulator --ros")
            wall, cpu, per_step = step_cost(args.fmu_dir, args.steps)
            print(f"wall {wall:.0f} us/step, CPU {cpu:.0f} us/step, {per_step:.2f} joint states taken per step")
        if "loss" in parts:
            print(f"load average {os.getloadavg()[0]:.2f}; the safe state when the device dies")
            loss(Path(tmp), args.fmu_dir, args.trials)


if __name__ == "__main__":
    main()
