"""Accuracy per cost of the coupling orders on the paper scenario (docs/verification.md, "Coupling orders").

    python benchmarks/bench_coupling.py [--couplings hold,linear,quadratic,continuous] [--stop-time 140]
                                        [--stable 0.004,0.005,0.007,0.008,0.01,0.02] [--repeat 2] [--slice 10]

1. Accuracy: scenarios/paper_5ms.json at 5 ms with each coupling, scenarios/paper_linear.json (5 ms, the
   best coupling: linear but for the master controller's inputs, one RK4 step of the arm a step; when
   --couplings names linear) and scenarios/paper.json at 1 ms with the zero-order hold, against the
   monolithic reference (RK4 at 1 ms, computed once): the largest difference of each component of X_l and
   X_r over the run, relative to its range (the worst of the six is printed).
2. Cost, in turns (--repeat rounds): the runs of a round go on in turns of --slice simulated seconds,
   each in its thread, one running at a time, so that every run sees the machine's speed of the same
   minutes (this machine changes speed within a run); wall time and CPU time of each run's thread (the least
   of the rounds), and the speed-up over the 1 ms hold run as the median (and range) of each round's ratio of
   CPU times (back-to-back runs gave ratios over a range of 2.6-4.5x in one slow hour: the machine's speed
   changed between them). A turn's first steps find the caches cold: slices of 10 s make that 14 times a run.
3. Stability: the largest step of --stable that stays bounded (|alpha X_l - X_r| below 100 to the end, no
   failure), per coupling, Gauss-Seidel and Jacobi.
The load average at the start is printed: measure on a quiet machine.
"""
from __future__ import annotations

import argparse
import os
import statistics
import threading
import time
from pathlib import Path

import numpy as np

from hsi_cosim import scenario
from hsi_cosim.studies.convergence import common_interval, compared_signals, differences
from hsi_cosim.studies.run import reference, simulate

ROOT = Path(__file__).resolve().parents[1]
PAPER_5MS, PAPER = ROOT / "scenarios" / "paper_5ms.json", ROOT / "scenarios" / "paper.json"
PAPER_LINEAR = ROOT / "scenarios" / "paper_linear.json"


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


class Turns:
    """Whose turn it is among the runs of a round in turns (see the module's list): one runs at a time."""

    def __init__(self, n: int) -> None:
        self.condition, self.turn, self.done = threading.Condition(), 0, [False] * n

    def wait(self, i: int) -> None:
        with self.condition:
            self.condition.wait_for(lambda: self.turn == i)

    def pass_on(self, i: int, finished: bool = False) -> None:
        """Run i's turn ends (and so does run i, if ``finished``): the next run that has not finished goes on."""
        with self.condition:
            self.done[i] = self.done[i] or finished
            left = [j for j in range(i + 1, i + 1 + len(self.done)) if not self.done[j % len(self.done)]]
            self.turn = left[0] % len(self.done) if left else -1
            self.condition.notify_all()


class Turn:
    """An observer of run i of a round in turns: at every ``slice`` simulated seconds it hands the turn on, and
    it adds up the wall and CPU time of its turns."""

    def __init__(self, turns: Turns, i: int, slice: float) -> None:
        self.turns, self.i, self.slice, self.next = turns, i, slice, slice
        self.wall = self.cpu = 0.0

    def on_start(self, view) -> None:
        pass

    def on_finish(self, view, error) -> None:
        pass

    def begin(self) -> None:
        self.turns.wait(self.i)
        self._wall, self._cpu = time.perf_counter(), time.thread_time()

    def end(self, finished: bool = False) -> None:
        self.wall += time.perf_counter() - self._wall
        self.cpu += time.thread_time() - self._cpu
        self.turns.pass_on(self.i, finished)

    def on_step(self, t: float, y) -> None:
        if t >= self.next - 1e-9:
            self.next += self.slice
            self.end()
            self.begin()


def in_turns(scenarios: list[scenario.Scenario], slice: float) -> list[tuple[float, float]]:
    """Wall and CPU time of each run of ``scenarios`` run in turns (see the module's list)."""
    turns = Turns(len(scenarios))
    observers = [Turn(turns, i, slice) for i in range(len(scenarios))]

    def run(i: int) -> None:
        observers[i].begin()
        try:
            simulate(scenarios[i], extra_observers=[observers[i]])
        finally:
            observers[i].end(finished=True)

    threads = [threading.Thread(target=run, args=(i,)) for i in range(len(scenarios))]
    for thread in threads:
        thread.start()
    for thread in threads:
        thread.join()
    return [(o.wall, o.cpu) for o in observers]


def accuracy_and_cost(couplings: list[str], stop: float, repeat: int, slice: float) -> None:
    """Parts 1 and 2 of the module's list."""
    interval = common_interval([0.005, 0.001], 0.05)
    ref = reference(load(PAPER, 0.001, "hold", stop, interval), 0.001)
    runs = {("5 ms", c): load(PAPER_5MS, 0.005, c, stop, interval) for c in couplings}
    if "linear" in couplings:
        runs[("5 ms", PAPER_LINEAR.name)] = scenario.load(PAPER_LINEAR, {"experiment.stop_time": stop,
                                                                        "experiment.output_interval": interval}, None)
    runs[("1 ms", "hold")] = load(PAPER, 0.001, "hold", stop, interval)
    errors = {}
    for key, sc in runs.items():  # one run each, alone: also loads the FMUs before the rounds
        run = simulate(sc)
        errors[key] = worst_error(run, ref) if not run.info.partial else float("inf")
    rounds = [dict(zip(runs, in_turns(list(runs.values()), slice))) for _ in range(repeat)]
    print(f"{'step':>5} {'coupling':<17} {'max error / range':>18} {'wall [s]':>9} {'CPU [s]':>8} "
          f"{'speed-up over 1 ms hold (median, range)':>40}")
    for key in runs:
        ratios = [r[("1 ms", "hold")][1] / r[key][1] for r in rounds]
        print(f"{key[0]:>5} {key[1]:<17} {100 * errors[key]:17.4f}% {min(r[key][0] for r in rounds):9.2f} "
              f"{min(r[key][1] for r in rounds):8.2f} {statistics.median(ratios):22.2f}x "
              f"({min(ratios):.2f}-{max(ratios):.2f})")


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
    p.add_argument("--repeat", type=int, default=2, help="rounds of part 2 (0: skip parts 1 and 2)")
    p.add_argument("--slice", type=float, default=10.0, help="simulated seconds of a run's turn in part 2")
    args = p.parse_args()
    couplings = args.couplings.split(",")
    print(f"load average {os.getloadavg()[0]:.2f} at the start", flush=True)
    if args.repeat > 0:
        accuracy_and_cost(couplings, args.stop_time, args.repeat, args.slice)
    steps = [float(h) for h in args.stable.split(",") if h]
    if steps:
        stability(couplings, steps, args.stop_time)


if __name__ == "__main__":
    main()
