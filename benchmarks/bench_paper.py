"""Speed of the paper scenario: wall time, real-time factor and the per-step cost split.

    python benchmarks/bench_paper.py [--steps 0.001,0.005] [--stop-time 140]

For each communication step, runs scenarios/paper.json (Gauss-Seidel) and
prints the wall time, the real-time factor (simulated seconds per wall
second), the mean cost of one communication step, and how it splits between
each FMU instance (its fmi2SetReal, fmi2GetReal and fmi2DoStep calls,
including the FMI call overhead) and the master (everything else: the
time loop, index gathering, finiteness checks, observers).
"""
from __future__ import annotations

import argparse
import time
from collections import defaultdict
from pathlib import Path

from hsi_cosim import scenario
from hsi_cosim.engine.fmu import FmuInstance
from hsi_cosim.studies.run import simulate

ROOT = Path(__file__).resolve().parents[1]


def timed_run(step: float, stop: float) -> tuple[dict, dict[str, float]]:
    spent: dict[str, float] = defaultdict(float)
    originals = {name: getattr(FmuInstance, name) for name in ("set_inputs", "get_outputs", "do_step")}

    def wrap(name: str):  # noqa: ANN202
        original = originals[name]

        def timed(self: FmuInstance, *args):  # noqa: ANN002, ANN202
            t0 = time.perf_counter()
            try:
                return original(self, *args)
            finally:
                spent[self.name] += time.perf_counter() - t0

        return timed

    for name in originals:
        setattr(FmuInstance, name, wrap(name))
    try:
        sc = scenario.load(ROOT / "scenarios" / "paper.json", {"experiment.step": step, "experiment.stop_time": stop})
        summary = simulate(sc).summary
    finally:
        for name, original in originals.items():
            setattr(FmuInstance, name, original)
    return summary, dict(spent)


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", default="0.001,0.005", help="communication steps [s], comma-separated")
    p.add_argument("--stop-time", type=float, default=140.0)
    args = p.parse_args()
    for step in [float(s) for s in args.steps.split(",")]:
        summary, spent = timed_run(step, args.stop_time)
        wall, n = summary["wall_time_s"], summary["steps"]
        print(f"step {step:g} s: {n} steps, wall {wall:.1f} s, real-time factor {summary['real_time_factor']:.2f}, "
              f"{1e6 * wall / n:.0f} us per step")
        fmus = sum(spent.values())
        for name, t in sorted(spent.items(), key=lambda kv: -kv[1]):
            print(f"  {name:<12} {1e6 * t / n:7.1f} us/step  {100 * t / wall:5.1f} %")
        print(f"  {'master':<12} {1e6 * (wall - fmus) / n:7.1f} us/step  {100 * (wall - fmus) / wall:5.1f} %"
              " (time loop, observers, initialization)")


if __name__ == "__main__":
    main()
