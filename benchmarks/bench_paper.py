"""Speed of the paper scenario: CPU time and wall time per communication step, split by FMU instance.

    python benchmarks/bench_paper.py [--configs 0.001:gauss-seidel,0.001:jacobi,0.005:gauss-seidel]
                                     [--stop-time 140] [--scenario scenarios/paper.json] [--direct-off]

For each configuration (communication step and algorithm) the scenario runs
twice in this process. The first, plain run gives the wall time and the CPU
time of this thread (time.thread_time, which another process's load hardly
changes), both per step, and the real-time factors. The second run times each
FMU instance's fmi2SetReal, fmi2GetReal and fmi2DoStep calls (FMI overhead
included; the rest is the master's); its timers add about 20 us per step, so
its split is given in shares as well. The load average at the start is
printed, with a warning above 0.5: figures taken on a loaded machine are
inflated 2-3 times. HSI_COSIM_KERNELS=numpy in the environment measures the
numpy path of the FMUs instead of the compiled one. With --direct-off each plain
run is followed by one with the FMUs' direct access turned off
(HSI_COSIM_DIRECT=0: every call through pythonfmu; docs/fmus.md), interleaved
in this process, so that the two are compared under the same load.
"""
from __future__ import annotations

import argparse
import os
import sys
import time
from collections import defaultdict
from pathlib import Path

from hsi_cosim import scenario
from hsi_cosim.engine.fmu import Fmu2Instance, Fmu3Instance
from hsi_cosim.studies.run import simulate

ROOT = Path(__file__).resolve().parents[1]


def plain_run(sc: scenario.Scenario) -> tuple[dict, float]:
    """(summary, CPU seconds of this thread) of one run without per-call timers."""
    cpu0 = time.thread_time()
    summary = simulate(sc).summary
    return summary, time.thread_time() - cpu0


def timed_run(sc: scenario.Scenario) -> tuple[dict[str, float], float]:
    """(CPU seconds per instance, CPU seconds of the whole run) of one run with per-call timers."""
    spent: dict[str, float] = defaultdict(float)
    originals = {(cls, name): getattr(cls, name) for cls in (Fmu2Instance, Fmu3Instance)
                 for name in ("send", "get_outputs", "do_step")}

    def wrap(original):
        def timed(self, *args):
            t0 = time.thread_time()
            try:
                return original(self, *args)
            finally:
                spent[self.name] += time.thread_time() - t0

        return timed

    for (cls, name), original in originals.items():
        setattr(cls, name, wrap(original))
    try:
        _, cpu = plain_run(sc)
    finally:
        for (cls, name), original in originals.items():
            setattr(cls, name, original)
    return dict(spent), cpu


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--configs", default="0.001:gauss-seidel,0.001:jacobi,0.005:gauss-seidel",
                   help="step:algorithm pairs, comma-separated")
    p.add_argument("--stop-time", type=float, default=140.0)
    p.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper.json"))
    p.add_argument("--direct-off", action="store_true",
                   help="also run each configuration with the FMUs' direct access off, interleaved")
    args = p.parse_args()
    load = os.getloadavg()[0]
    kernels = os.environ.get("HSI_COSIM_KERNELS", "numba (when installed)")
    print(f"load average at the start: {load:.2f}; FMU kernels: {kernels}")
    if load > 0.5:
        print("WARNING: the machine is loaded (load average above 0.5); the figures below are inflated")
    for config in args.configs.split(","):
        step_text, algorithm = config.split(":")
        step = float(step_text)
        sc = scenario.load(Path(args.scenario), {"experiment.step": step, "experiment.stop_time": args.stop_time,
                                                 "experiment.algorithm": algorithm})
        for direct in ("1", "0") if args.direct_off else ("1",):
            os.environ["HSI_COSIM_DIRECT"] = direct  # read by each FMU's loader at instantiation
            summary, cpu = plain_run(sc)
            wall, n = summary["wall_time_s"], summary["steps"]
            simulated = summary["time_reached"] - summary["start_time"]
            label = "" if direct == "1" else " (direct access off)"
            print(f"{Path(args.scenario).stem} step {step:g} s, {algorithm}{label}: {n} steps; wall {wall:.1f} s "
                  f"({1e6 * wall / n:.0f} us/step, real-time factor {summary['real_time_factor']:.2f}); "
                  f"CPU {cpu:.1f} s ({1e6 * cpu / n:.0f} us/step, real-time factor {simulated / cpu:.2f})")
        os.environ["HSI_COSIM_DIRECT"] = "1"
        spent, cpu = timed_run(sc)
        print(f"  split (a run with per-call timers, CPU {1e6 * cpu / n:.0f} us/step):")
        for name, t in sorted(spent.items(), key=lambda kv: -kv[1]):
            print(f"  {name:<12} {1e6 * t / n:7.1f} us/step CPU  {100 * t / cpu:5.1f} %")
        rest = cpu - sum(spent.values())
        print(f"  {'master':<12} {1e6 * rest / n:7.1f} us/step CPU  {100 * rest / cpu:5.1f} % "
              "(time loop, observers, initialization)")


if __name__ == "__main__":
    main()
    sys.stdout.flush()
    os._exit(0)  # as hsi-cosim: pythonfmu's exit-time finalizer can abort a normal exit (docs/fmus.md)
