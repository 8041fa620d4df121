"""What bounds the paper loop's communication step (docs/verification.md, "Coupling orders"): the sampled swarm loop.

    python benchmarks/bench_stability.py [--steps 0.005,0.01,0.02] [--window 82.9,83.3]

1. Multi-rate split (step_multiple, docs/master.md): scenarios/paper_5ms.json at a base step h with the swarm
   loop (SwarmPlant and SwarmController) at h and the other five instances at 2 h, and the reverse; bounded
   or not over 140 s (|alpha X_l - X_r| below 100, no failure). The half whose step decides is the one that
   destabilizes the loop.
2. Along the run at each step of --steps (recorded at every step): the swarm loop linearized at the recorded
   state, A = [[0, I], [0, -c/m]] + [0; 1/m] K with K = du_r/d(q_r, dq_r) by central differences of
   SwarmLaw.evaluate (the received X_l(t - T_l), dX_l(t - T_l) and Theta_hat_r frozen), and the spectral
   radius rho of its sampled form with u_r held over a step of h, the plant exact: Phi + Gamma K. Printed:
   the largest |eigenvalue| of A over the run (when, and rho there), and over --window, every 10 ms, the
   fastest eigenvalue, the spectral abscissa of A and rho at each step. A sampled loop with u held is
   lost where h |lambda| of a real mode passes about 2 (rho > 1 beyond the continuous loop's own growth).
"""
from __future__ import annotations

import argparse
import json
import os
import tempfile
from pathlib import Path

import numpy as np
from scipy.linalg import expm

from hsi_cosim import scenario
from hsi_cosim.paper.system import PaperSystem
from hsi_cosim.studies.run import simulate

ROOT = Path(__file__).resolve().parents[1]
PAPER_5MS = ROOT / "scenarios" / "paper_5ms.json"
SWARM_LOOP = ("swarm", "swarm_ctrl")


def bounded_split(h: float, slow: tuple[str, ...]) -> bool:
    """Part 1: the scenario at base step h with the instances ``slow`` at 2 h."""
    raw = json.loads(PAPER_5MS.read_text())
    for name in slow:
        raw["instances"][name]["step_multiple"] = 2
    raw["experiment"].update(step=h, output_interval=2 * h)
    with tempfile.TemporaryDirectory() as tmp:
        path = Path(tmp) / "split.json"
        path.write_text(json.dumps(raw))
        run = simulate(scenario.load(path, {}, None))
    return not run.info.partial and bool(np.all(np.abs(run.trajectory.error) < 100.0))


class SampledSwarmLoop:
    """Part 2: the linearized swarm loop of one run of the scenario at step h."""

    def __init__(self, h: float) -> None:
        sc = scenario.load(PAPER_5MS, {"experiment.step": h, "experiment.output_interval": h}, None)
        self.run = simulate(sc)
        system = PaperSystem.from_scenario(sc)
        self.law, self.T_l, self.h = system.swarm_law, system.T_l, h
        self.q, self.dq = self.signal("swarm.q_r"), self.signal("swarm.dq_r")
        self.theta = self.signal("swarm_ctrl.Theta_hat_r")
        self.X_l, self.dX_l = self.signal("master_arm.X_l"), self.signal("master_arm.dX_l")
        rn = self.q.shape[1]
        m = self.per_coordinate(system.plant.m, system.robots, system.dims, rn)
        c = self.per_coordinate(system.plant.c, system.robots, system.dims, rn)
        zero, one = np.zeros((rn, rn)), np.eye(rn)
        self.A0 = np.block([[zero, one], [zero, -np.diag(c / m)]])
        self.B = np.vstack([zero, np.diag(1.0 / m)])

    @staticmethod
    def per_coordinate(v: np.ndarray, robots: int, dims: int, rn: int) -> np.ndarray:
        v = np.atleast_1d(v).astype(float)
        return np.full(rn, v[0]) if v.size == 1 else np.repeat(v, dims) if v.size == robots else v

    def signal(self, name: str) -> np.ndarray:
        cols = [i for i, c in enumerate(self.run.columns) if c == name or c.startswith(name + "[")]
        return self.run.values[:, cols]

    def zoh(self, h: float) -> tuple[np.ndarray, np.ndarray]:
        """Phi, Gamma of the plant over h with u held (the exact discretization)."""
        n, k = self.A0.shape[0], self.B.shape[1]
        M = np.zeros((n + k, n + k))
        M[:n, :n], M[:n, n:] = self.A0 * h, self.B * h
        E = expm(M)
        return E[:n, :n], E[:n, n:]

    def gain(self, k: int, eps: float = 1e-6) -> np.ndarray:
        """K = du_r/d(q_r, dq_r) at recorded point k, central differences."""
        t = self.run.times[k]
        received = [np.array([np.interp(t - self.T_l, self.run.times, s[:, j]) for j in range(s.shape[1])])
                    for s in (self.X_l, self.dX_l)]
        x0, rn = np.concatenate([self.q[k], self.dq[k]]), self.q.shape[1]
        K = np.empty((rn, 2 * rn))
        for i in range(2 * rn):
            e = np.zeros(2 * rn)
            e[i] = eps
            up, down = (self.law.evaluate(x[:rn], x[rn:], *received, self.theta[k]).u for x in (x0 + e, x0 - e))
            K[:, i] = (up - down) / (2 * eps)
        return K

    def at(self, k: int, steps: list[float]) -> tuple[complex, float, list[float]]:
        """The fastest eigenvalue and the spectral abscissa of A at point k, and rho at each step."""
        K = self.gain(k)
        lam = np.linalg.eigvals(self.A0 + self.B @ K)
        rho = [float(max(abs(np.linalg.eigvals(P + G @ K)))) for P, G in (self.zoh(h) for h in steps)]
        return lam[np.argmax(abs(lam))], float(lam.real.max()), rho


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--steps", default="0.005,0.01,0.02")
    p.add_argument("--window", default="82.9,83.3", help="times [s] to print point by point")
    args = p.parse_args()
    steps = [float(h) for h in args.steps.split(",")]
    t0, t1 = (float(t) for t in args.window.split(","))
    print(f"load average {os.getloadavg()[0]:.2f} at the start", flush=True)
    others = ("human", "master_arm", "master_ctrl", "delay_l2r", "delay_r2l")
    h = 0.01
    print(f"base step {h:g} s: swarm loop at {h:g} s, the rest at {2 * h:g} s: "
          f"{'bounded' if bounded_split(h, others) else 'diverges'}; swarm loop at {2 * h:g} s, the rest at "
          f"{h:g} s: {'bounded' if bounded_split(h, SWARM_LOOP) else 'diverges'}", flush=True)
    for h in steps:
        loop = SampledSwarmLoop(h)
        times = loop.run.times
        ending = f"diverged at {times[-1]:.3f} s" if loop.run.info.partial else "bounded"
        print(f"\nstep {h:g} s: {ending}")
        fastest = max(range(0, len(times), max(1, round(0.01 / h))), key=lambda k: abs(loop.at(k, [])[0]))
        lam, _, rho = loop.at(fastest, [h])
        print(f"  largest |lambda| over the run {abs(lam):.0f} 1/s at {times[fastest]:.3f} s "
              f"(h |lambda| = {h * abs(lam):.2f}, rho = {rho[0]:.3f})")
        print(f"  {'t [s]':>8} {'fastest lambda':>16} {'abscissa':>9} "
              + " ".join(f"rho({s:g})".rjust(10) for s in steps))
        for k in np.flatnonzero((times >= t0) & (times <= t1))[::max(1, round(0.01 / h))]:  # every 10 ms
            lam, abscissa, rho = loop.at(k, steps)
            print(f"  {times[k]:8.3f} {lam.real:9.1f}{lam.imag:+6.1f}j {abscissa:9.2f} "
                  + " ".join(f"{r:10.4f}" for r in rho), flush=True)


if __name__ == "__main__":
    main()
