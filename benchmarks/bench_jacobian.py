"""The swarm loop's interface Jacobian (docs/master.md, "Interface Jacobian"): stability, accuracy and cost.

    python benchmarks/bench_jacobian.py [--steps 0.01,0.02,0.04,0.05,0.1] [--stop-time 140]

For each step, scenarios/paper_jacobian.json (the swarm controller gives K_r = du_r/d(q_r, dq_r), the plant steps
exactly for u_r + K_r (x - x_k)) and scenarios/paper_5ms.json (u_r held) at that step, Gauss-Seidel and Jacobi:
bounded over the run or not (|alpha X_l - X_r| below 100, no failure), the largest difference of the six X
signals from the monolithic reference (RK4 at 1 ms) relative to its range, wall time and this thread's CPU time;
and the 1 ms hold run (scenarios/paper.json) for scale. The load average at the start is printed.
"""
from __future__ import annotations

import argparse
import os
from pathlib import Path

from bench_coupling import PAPER, PAPER_5MS, load, stayed_bounded, timed, worst_error

from hsi_cosim.studies.convergence import common_interval
from hsi_cosim.studies.run import reference

JACOBIAN = Path(__file__).resolve().parents[1] / "scenarios" / "paper_jacobian.json"


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", default="0.01,0.02,0.04,0.05,0.1")
    p.add_argument("--stop-time", type=float, default=140.0)
    args = p.parse_args()
    steps = [float(h) for h in args.steps.split(",")]
    stop = args.stop_time
    print(f"load average {os.getloadavg()[0]:.2f} at the start", flush=True)
    interval = common_interval([*steps, 0.001], 0.1)
    ref = reference(load(PAPER, 0.001, "hold", stop, interval), 0.001)
    _, wall, cpu = timed(load(PAPER, 0.001, "hold", stop, interval))
    print(f"1 ms hold (scenarios/paper.json): wall {wall:.2f} s, CPU {cpu:.2f} s", flush=True)
    print(f"{'step':>6} {'algorithm':<13} {'input':<9} {'bounded':>8} {'max error / range':>18} {'wall [s]':>9} "
          f"{'CPU [s]':>8}")
    for h in steps:
        for algorithm in ("gauss-seidel", "jacobi"):
            for name, path in (("K_r", JACOBIAN), ("held", PAPER_5MS)):
                run, wall, cpu = timed(load(path, h, "hold", stop, interval, algorithm))
                bounded = stayed_bounded(run)
                error = f"{100 * worst_error(run, ref):17.4f}%" if bounded else f"{'-':>18}"
                print(f"{h * 1e3:4g} ms {algorithm:<13} {name:<9} {'yes' if bounded else 'no':>8} {error} "
                      f"{wall:9.2f} {cpu:8.2f}", flush=True)


if __name__ == "__main__":
    main()
