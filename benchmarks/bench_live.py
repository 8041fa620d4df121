"""Deadlines of `hsi-cosim live` at 1 kHz: the live scenarios against the machine's own floor, quiet and loaded.

    python benchmarks/bench_live.py [--duration 60] [--scenarios scenarios/paper.json,scenarios/paper_multirate.json]
                                    [--stress] [--floor-only]

For each condition (quiet; with --stress also under a background load of one
core: a process spinning unpinned, as `stress -c 1` does) it paces, one after
the other in this process:

- the floor: the same Pacer (hsi_cosim.engine.pacing) with no work between its
  points, so that its misses are the machine's (its interruptions of a spinning
  CPU), not ours;
- each scenario, as `hsi-cosim live SCENARIO --stop-time DURATION` does
  (studies.live.simulate_live: the trial, the warm-up step, one CPU, the spin).

It prints the points, the deadline misses (released more than 50 us after their
deadline) and their share, p99, p99.9 and the worst lateness, and the scheduling
the pacer got. The first point is the untimed warm-up (every FMU's first doStep).
The load average at the start is printed, with a warning above 0.5 (quiet runs).
"""
from __future__ import annotations

import argparse
import multiprocessing
import os
import sys
import time
from pathlib import Path

import numpy as np

from hsi_cosim import scenario
from hsi_cosim.engine.master import Experiment
from hsi_cosim.engine.pacing import Pacer
from hsi_cosim.studies.live import simulate_live

ROOT = Path(__file__).resolve().parents[1]


class _View:
    """What the Pacer reads of a run (RunView): the experiment."""

    def __init__(self, experiment: Experiment) -> None:
        self.experiment = experiment

    def stop(self, instance: str, t: float, cause: str) -> None:  # never asked: the floor keeps up
        raise RuntimeError(cause)


def floor(duration: float, step: float = 0.001) -> dict:
    """The Pacer's figures for ``duration`` seconds of points with no work between them."""
    experiment = Experiment(0.0, duration, step)
    pacer = Pacer(1.0, realtime=True)
    pacer.on_start(_View(experiment))
    y = np.zeros(1)
    try:
        for k in range(experiment.steps + 1):
            pacer.on_step(k * step, y)
    finally:
        pacer.on_finish(None, None)
    return pacer.summary()


def scenario_run(path: Path, duration: float) -> dict:
    sc = scenario.load(path, {"experiment.stop_time": duration})
    result, _ = simulate_live(sc)
    return result.summary["live"]


def line(label: str, live: dict) -> str:
    return (f"{label:<28} {live['points']:6d} points, {live['deadline_misses']:4d} misses "
            f"({100 * live['late_fraction']:.3f} %), p99 {1e6 * live['p99_lateness_s']:5.0f} us, "
            f"p99.9 {1e6 * live['p999_lateness_s']:5.0f} us, worst {1e3 * live['max_lateness_s']:5.2f} ms; "
            f"{live['scheduling']['policy']}, warm-up {live['warm_up_steps']} step")


def _spin() -> None:
    while True:
        pass


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--duration", type=float, default=60.0, help="paced seconds per run")
    p.add_argument("--scenarios", default="scenarios/paper.json,scenarios/paper_multirate.json")
    p.add_argument("--stress", action="store_true", help="also run everything under one core of background load")
    p.add_argument("--floor-only", action="store_true", help="the floor only, no scenario")
    args = p.parse_args()
    paths = [] if args.floor_only else [ROOT / s for s in args.scenarios.split(",")]
    load = os.getloadavg()[0]
    print(f"load average at the start: {load:.2f}; {args.duration:g} s a run at 1 kHz")
    if load > 0.5:
        print("WARNING: the machine is loaded (load average above 0.5); the quiet figures below are inflated")
    for stressed in (False, True) if args.stress else (False,):
        stress = None
        if stressed:
            stress = multiprocessing.get_context("spawn").Process(target=_spin, daemon=True)
            stress.start()
            time.sleep(1.0)
        condition = "one core loaded" if stressed else "quiet"
        try:
            print(line(f"floor ({condition})", floor(args.duration)), flush=True)
            for path in paths:
                print(line(f"{path.stem} ({condition})", scenario_run(path, args.duration)), flush=True)
        finally:
            if stress is not None:
                stress.terminate()
                stress.join()


if __name__ == "__main__":
    main()
    sys.stdout.flush()
    os._exit(0)  # as hsi-cosim: pythonfmu's exit-time finalizer can abort a normal exit (docs/fmus.md)
