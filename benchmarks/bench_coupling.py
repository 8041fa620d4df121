"""Accuracy per cost of the coupling orders on the paper scenario (docs/verification.md, "Coupling orders").

    python benchmarks/bench_coupling.py [--couplings hold,linear,quadratic,continuous] [--stop-time 140]
                                        [--stable 0.004,0.005,0.007,0.008,0.01,0.02] [--repeat 2]

1. Accuracy: scenarios/paper_5ms.json at 5 ms with each coupling, and scenarios/paper.json at 1 ms with the
   zero-order hold, against the monolithic reference (RK4 at 1 ms, computed once): the largest difference of
   each component of X_l and X_r over the run, relative to its range (the worst of the six is printed).
2. Cost, interleaved in this process (--repeat rounds, the order reversed every other round): wall time and
   CPU time of this thread of the 5 ms run of each coupling and of the 1 ms hold run (the least of the
   rounds), and the speed-up over the 1 ms hold run as the median (and range) of each round's ratio: the
   runs of a round are back to back, so a change of the machine's speed between rounds does not enter it.
3. Stability: the largest step of --stable that stays bounded (|alpha X_l - X_r| below 100 to the end, no
   failure), per coupling, Gauss-Seidel and Jacobi.
The load average at the start is printed: measure on a quiet machine.
"""
from __future__ import annotations

import argparse
import os
import statistics
import time
from pathlib import Path

import numpy as np

from hsi_cosim import scenario
from hsi_cosim.studies.convergence import common_interval, compared_signals, differences
from hsi_cosim.studies.run import reference, simulate

ROOT = Path(__file__).resolve().parents[1]
PAPER_5MS, PAPER = ROOT / "scenarios" / "paper_5ms.json", ROOT / "scenarios" / "paper.json"


def load(path: Path, step: float, coupling: str, stop: float, interval: float,
         algorithm: str = "gauss-seidel") -> scenario.Scenario:
    return scenario.load(path, {"experiment.step": step, "experiment.coupling": coupling,
                                "experiment.stop_time": stop, "experiment.output_interval": interval,
                                "experiment.algorithm": algorithm}, None)


def worst_error(run, ref) -> float:
    """The largest max |run - ref| / range over the components of X_l and X_r."""
    signals = compared_signals(run, ref.system.roles)
    d = differences(run, ref, signals)
    span = np.ptp(ref.values[:, [ref.signals.index(c) for c in signals]], axis=0)
    return float(np.max(np.abs(d).max(axis=0) / span))


def timed(sc: scenario.Scenario) -> tuple[object, float, float]:
    wall0, cpu0 = time.perf_counter(), time.thread_time()
    run = simulate(sc)
    return run, time.perf_counter() - wall0, time.thread_time() - cpu0


def stayed_bounded(run) -> bool:
    """Whether a run reached its stop with |alpha X_l - X_r| below 100 throughout."""
    return not run.info.partial and bool(np.all(np.abs(run.trajectory.error) < 100.0))


def bounded(sc: scenario.Scenario) -> bool:
    return stayed_bounded(simulate(sc))


def accuracy_and_cost(couplings: list[str], stop: float, repeat: int) -> None:
    """Parts 1 and 2 of the module's list."""
    interval = common_interval([0.005, 0.001], 0.05)
    ref = reference(load(PAPER, 0.001, "hold", stop, interval), 0.001)
    runs = {("5 ms", c): load(PAPER_5MS, 0.005, c, stop, interval) for c in couplings}
    runs[("1 ms", "hold")] = load(PAPER, 0.001, "hold", stop, interval)
    walls: dict = {k: [] for k in runs}
    cpus: dict = {k: [] for k in runs}
    errors: dict = {}
    for r in range(repeat):  # interleaved: the same load for every configuration
        for key, sc in (runs.items() if r % 2 == 0 else reversed(runs.items())):
            run, wall, cpu = timed(sc)
            walls[key].append(wall)
            cpus[key].append(cpu)
            errors[key] = worst_error(run, ref) if not run.info.partial else float("inf")
    base = walls[("1 ms", "hold")]
    print(f"{'step':>5} {'coupling':<11} {'max error / range':>18} {'wall [s]':>9} {'CPU [s]':>8} "
          f"{'speed-up over 1 ms hold (median, range)':>40}")
    for key in runs:
        ratios = [b / w for b, w in zip(base, walls[key])]
        print(f"{key[0]:>5} {key[1]:<11} {100 * errors[key]:17.4f}% {min(walls[key]):9.2f} {min(cpus[key]):8.2f} "
              f"{statistics.median(ratios):22.2f}x ({min(ratios):.2f}-{max(ratios):.2f})")


def stability(couplings: list[str], steps: list[float], stop: float) -> None:
    """Part 3 of the module's list."""
    for algorithm in ("gauss-seidel", "jacobi"):
        for c in couplings:
            stable = [h for h in steps if bounded(load(PAPER_5MS, h, c, stop, common_interval([h], 0.05),
                                                       algorithm))]
            print(f"largest bounded step, {algorithm}, {c}: {max(stable) if stable else 'none'} s "
                  f"(bounded: {', '.join(f'{h:g}' for h in stable) or 'none'})", flush=True)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--couplings", default="hold,linear,quadratic,continuous")
    p.add_argument("--stop-time", type=float, default=140.0)
    p.add_argument("--stable", default="0.004,0.005,0.007,0.008,0.01,0.02", help="steps to try ('': none)")
    p.add_argument("--repeat", type=int, default=2, help="rounds of parts 1 and 2 (0: skip them)")
    args = p.parse_args()
    couplings = args.couplings.split(",")
    print(f"load average {os.getloadavg()[0]:.2f} at the start", flush=True)
    if args.repeat > 0:
        accuracy_and_cost(couplings, args.stop_time, args.repeat)
    steps = [float(h) for h in args.stable.split(",") if h]
    if steps:
        stability(couplings, steps, args.stop_time)


if __name__ == "__main__":
    main()
