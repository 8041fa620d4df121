"""Cost of a communication step against the number of robots, on the compiled and the numpy path.

    python benchmarks/bench_scaling.py [--robots 8,32,128,200,512,1024] [--steps 200] [--step 0.005]
                                       [--plot docs/scaling.png]

For each N, scenarios/swarm128.json scaled to N robots (hsi_cosim.paper.scaled)
runs for ``--steps`` communication steps in a fresh process per path
(HSI_COSIM_KERNELS=numba or numpy is read when an FMU loads its kernels), after
one untimed step. Printed per N and path: the time loop's wall time per step
(summary.json's, instantiation excluded) and the CPU time (time.thread_time) the
swarm controller's calls take in it (fmi2SetReal, fmi2GetReal, fmi2DoStep: its
law runs when its outputs are asked for); then the exponent p of cost ~ N^p
fitted by least squares on log-log axes over N >= 128, where the pair terms
dominate. The load average at the start is printed: figures taken on a loaded
machine are inflated.
"""
from __future__ import annotations

import argparse
import json
import os
import subprocess
import sys
import time
from pathlib import Path

import numpy as np

ROOT = Path(__file__).resolve().parents[1]


def one(robots: int, steps: int, step: float) -> dict[str, float]:
    """In this process: the scaled scenario's cost per step (run after one untimed step)."""
    from hsi_cosim.engine.fmu import Fmu2Instance
    from hsi_cosim.paper.scaled import scaled_swarm
    from hsi_cosim.scenario.loader import from_dict
    from hsi_cosim.studies.run import simulate

    raw = scaled_swarm(json.loads((ROOT / "scenarios" / "swarm128.json").read_text()), robots, step)
    raw["experiment"]["stop_time"] = step * steps  # recorded every output_interval, as the scenario says
    sc = from_dict(raw, f"swarm{robots}", ROOT / "scenarios")
    spent = {"swarm": 0.0}

    def timed(original):
        def call(self, *args):
            if self.name != "swarm_ctrl":
                return original(self, *args)
            t0 = time.thread_time()
            try:
                return original(self, *args)
            finally:
                spent["swarm"] += time.thread_time() - t0
        return call

    warm = {**raw, "experiment": {**raw["experiment"], "stop_time": raw["experiment"]["output_interval"]}}
    simulate(from_dict(warm, "warm-up", ROOT / "scenarios"))
    for name in ("send", "get_outputs", "do_step"):
        setattr(Fmu2Instance, name, timed(getattr(Fmu2Instance, name)))
    result = simulate(sc)
    n = result.summary["steps"]
    return {"wall_us": 1e6 * result.summary["wall_time_s"] / n, "swarm_us": 1e6 * spent["swarm"] / n}


def fit(ns: list[int], costs: list[float]) -> float:
    big = [(n, c) for n, c in zip(ns, costs) if n >= 128]
    x, y = np.log([n for n, _ in big]), np.log([c for _, c in big])
    return float(np.polyfit(x, y, 1)[0])


def plot(table: dict[str, dict[int, dict[str, float]]], path: Path) -> None:
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt

    fig, ax = plt.subplots(figsize=(5.6, 4.0))
    for kernels, rows in table.items():
        ns = sorted(rows)
        for key, style in (("wall_us", "-o"), ("swarm_us", "--s")):
            costs = [rows[n][key] for n in ns]
            label = f"{kernels}: {'step' if key == 'wall_us' else 'swarm controller'} (N^{fit(ns, costs):.2f})"
            ax.loglog(ns, costs, style, label=label)
    ax.set_xlabel("robots N")
    ax.set_ylabel("time per communication step [us]")
    ax.grid(True, which="both", alpha=0.3)
    ax.legend(fontsize=7)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--robots", default="8,32,128,200,512,1024")
    ap.add_argument("--steps", type=int, default=400)
    ap.add_argument("--step", type=float, default=0.005)
    ap.add_argument("--plot", type=Path)
    ap.add_argument("--one", nargs=2, help=argparse.SUPPRESS)  # robots kernels: a run of this process
    args = ap.parse_args()
    if args.one:
        print(json.dumps(one(int(args.one[0]), args.steps, args.step)))
        return
    print(f"load average {os.getloadavg()[0]:.2f}; {args.steps} steps of {args.step:g} s per run")
    ns = [int(n) for n in args.robots.split(",")]
    table: dict[str, dict[int, dict[str, float]]] = {"numba": {}, "numpy": {}}
    print(f"{'N':>6} {'path':>6} {'wall us/step':>13} {'swarm controller CPU us/step':>29}")
    for n in ns:
        for kernels in table:
            env = {**os.environ, "HSI_COSIM_KERNELS": kernels}
            done = subprocess.run([sys.executable, __file__, "--one", str(n), kernels, "--steps", str(args.steps),
                                   "--step", str(args.step)], env=env, capture_output=True, text=True, check=True)
            row = table[kernels][n] = json.loads(done.stdout.splitlines()[-1])
            print(f"{n:>6} {kernels:>6} {row['wall_us']:>13.1f} {row['swarm_us']:>29.1f}")
    for kernels, rows in table.items():
        ns_ = sorted(rows)
        print(f"{kernels}: cost per step ~ N^{fit(ns_, [rows[n]['wall_us'] for n in ns_]):.2f}, the swarm "
              f"controller ~ N^{fit(ns_, [rows[n]['swarm_us'] for n in ns_]):.2f} (N >= 128)")
    if args.plot:
        plot(table, args.plot)
        print(f"wrote {args.plot}")


if __name__ == "__main__":
    main()
