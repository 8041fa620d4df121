"""Monolithic reference: the human-swarm scenario as one delay ODE, without FMI.

The model library's functions are composed directly: the arm (1), the swarm
(4), the human, and the two control laws in continuous time, with the adaptive
estimates (13) as states. The delayed signals X(t - T), dX(t - T) are read from
the history of accepted steps (cubic Hermite interpolation of X with its
derivative dX, linear interpolation of dX; before t0 the history is constant,
as in the DelayLine FMU). The ODE is integrated with fixed-step RK4.

The scenario must be the paper's topology: its ``analysis`` block names the
human, master_arm, master_controller, swarm_controller and swarm instances and,
when there are delays, delay_l2r and delay_r2l (absent: no delay). Every
parameter is read from the scenario (or the FMU's default), so a run and its
reference describe the same system.
"""
from __future__ import annotations

import time
from dataclasses import dataclass

import numpy as np

from components import phantom_omni as omni
from components import swarm
from components.tasks import J_r, distances, f_r
from hsi_cosim.engine.interrupt import Interruption
from hsi_cosim.engine.master import Experiment, RunInfo
from hsi_cosim.engine.observers import Bar, SampledSeries
from hsi_cosim.engine.signals import Signal
from hsi_cosim.errors import SimulationError
from hsi_cosim.paper.system import MODELS, PaperSystem


class History:
    """Samples of a signal X and its derivative dX at accepted steps, for delayed reads."""

    def __init__(self, t0: float, X: np.ndarray, dX: np.ndarray) -> None:
        self.t, self.X, self.dX = [t0], [X.copy()], [dX.copy()]

    def append(self, t: float, X: np.ndarray, dX: np.ndarray) -> None:
        self.t.append(t)
        self.X.append(X.copy())
        self.dX.append(dX.copy())

    def at(self, tau: float, h: float) -> tuple[np.ndarray, np.ndarray]:
        """X(tau), dX(tau); constant before the first sample and after the last (samples h apart)."""
        if tau <= self.t[0]:
            return self.X[0], self.dX[0]
        k = min(int((tau - self.t[0]) / h), len(self.t) - 1)
        if k + 1 >= len(self.t):
            return self.X[-1], self.dX[-1]
        s = (tau - self.t[k]) / h
        s2, s3 = s * s, s * s * s
        X = ((2 * s3 - 3 * s2 + 1) * self.X[k] + (s3 - 2 * s2 + s) * h * self.dX[k]
             + (-2 * s3 + 3 * s2) * self.X[k + 1] + (s3 - s2) * h * self.dX[k + 1])
        return X, (1 - s) * self.dX[k] + s * self.dX[k + 1]


@dataclass
class ReferenceSystem:
    """The scenario's blocks as one ODE, with its instance names for the result columns."""

    system: PaperSystem
    x0: np.ndarray

    @classmethod
    def of(cls, system: PaperSystem) -> ReferenceSystem:
        system.require(*MODELS, what="the reference")
        x0 = np.concatenate([system.arm.q_l_0, system.arm.dq_l_0, system.theta_hat_l_0, system.plant.q_r_0,
                             system.plant.dq_r_0, system.theta_hat_r_0])
        return cls(system, x0)

    def split(self, x: np.ndarray) -> tuple[np.ndarray, ...]:
        rn = (x.size - 14) // 4
        i = np.cumsum([3, 3, 8, rn, rn])
        return tuple(np.split(x, i))

    def evaluate(self, t: float, x: np.ndarray, hist_l: History, hist_r: History, h: float,
                 step_start: float | None = None) -> tuple[np.ndarray, dict[tuple[str, str], np.ndarray]]:
        """dx/dt and every signal at (t, x); ``step_start``: the start of the RK4 step whose stage this is (the
        human's target is that of the step's start: a switch at the step's end would otherwise enter its last
        stage, an O(h) error per switch that made the reference first order)."""
        s = self.system
        arm = s.arm.parameters
        q_l, dq_l, th_l, q_r, dq_r, th_r = self.split(x)
        J_l = omni.J_l(q_l, arm.l1, arm.l2)
        X_l, dX_l = omni.f_l(q_l, arm.l1, arm.l2), J_l @ dq_l
        X_l_d, dX_l_d = (X_l, dX_l) if s.T_l == 0 else hist_l.at(t - s.T_l, h)
        law = s.swarm_law
        if s.T_r == 0:
            X_r_d, dX_r_d = f_r(q_r, law.tasks, s.dims), J_r(q_r, law.tasks, s.dims) @ dq_r
        else:
            X_r_d, dX_r_d = hist_r.at(t - s.T_r, h)
        F_l = s.human.force(t, X_l, dX_l, step_start)
        ml = s.master_law.evaluate(q_l, dq_l, X_r_d, dX_r_d, th_l)
        sr = law.evaluate(q_r, dq_r, X_l_d, dX_l_d, th_r)
        dx_arm = omni.state_derivative(x[:6], ml.u, F_l, s.arm.theta_l, arm.l1, arm.l2)
        ddq_r = swarm.acceleration(dq_r, sr.u, np.repeat(s.plant.m, s.dims), np.repeat(s.plant.c, s.dims))
        d_obstacle, d_robot = distances(sr.d2_min, sr.do2)
        n = s.roles
        arm_i, ml_i, sc_i = n["master_arm"], n["master_controller"], n["swarm_controller"]
        signals = {
            (arm_i, "q_l"): q_l, (arm_i, "dq_l"): dq_l, (arm_i, "X_l"): X_l, (arm_i, "dX_l"): dX_l,
            (n["human"], "F_l"): F_l,
            (ml_i, "u_l"): ml.u, (ml_i, "e_l"): ml.e, (ml_i, "s_l"): ml.s, (ml_i, "p_l"): ml.p,
            (ml_i, "Theta_hat_l"): th_l,
            (n["swarm"], "q_r"): q_r, (n["swarm"], "dq_r"): dq_r,
            (sc_i, "u_r"): sr.u, (sc_i, "X_r"): sr.X, (sc_i, "dX_r"): sr.dX, (sc_i, "e_r"): sr.e,
            (sc_i, "s_r"): sr.s, (sc_i, "p_r"): sr.p, (sc_i, "Theta_hat_r"): th_r,
            (sc_i, "d_obstacle_min"): d_obstacle, (sc_i, "d_robot_min"): np.array([d_robot]),
        }
        return np.concatenate([dx_arm, ml.dtheta, dq_r, ddq_r, sr.dtheta]), signals


def simulate_reference(system: PaperSystem, experiment: Experiment, h: float, columns: list[Signal],
                       output_interval: float, minimum: list[Signal] = (), interruption: Interruption | None = None,
                       states: dict[float, np.ndarray] | None = None, progress: bool = False
                       ) -> tuple[RunInfo, np.ndarray, np.ndarray, np.ndarray]:
    """Integrate the reference with RK4 step h from experiment.start_time to experiment.stop_time;
    record ``columns`` by the rule of SampledSeries at output_interval.

    Returns (info, times, values, minima of the ``minimum`` signals over every step). A signal
    recorded in ``interruption`` stops the integration at the next step (info.interrupted).
    ``states``: times whose ODE state (the step point nearest each) is filled in. ``progress``: a progress bar
    in simulated seconds on stderr (once the integration takes more than a second).
    """
    wanted = {int(round((t - experiment.start_time) / h)): t for t in (states or {})}
    stop = interruption or Interruption()
    ref = ReferenceSystem.of(system)
    t0, steps = experiment.start_time, int(round((experiment.stop_time - experiment.start_time) / h))
    series = SampledSeries.for_interval(output_interval, h)
    x = ref.x0.copy()
    hist_l = History(t0, np.zeros(3), np.zeros(3))
    hist_r = History(t0, np.zeros(3), np.zeros(3))
    _, sig = ref.evaluate(t0, x, hist_l, hist_r, h)
    arm, ctrl = system.roles["master_arm"], system.roles["swarm_controller"]
    hist_l = History(t0, sig[arm, "X_l"], sig[arm, "dX_l"])
    hist_r = History(t0, sig[ctrl, "X_r"], sig[ctrl, "dX_r"])
    layout, min_layout = _layout(sig, columns), _layout(sig, list(minimum))
    minima = np.full(len(minimum), np.inf)
    info = RunInfo()
    wall0 = time.perf_counter()
    t = t0
    bar = Bar(experiment.stop_time - t0, "reference", disable=not progress)
    try:
        for k in range(steps + 1):
            t = t0 + k * h
            bar.at(t - t0)
            dx1, sig = ref.evaluate(t, x, hist_l, hist_r, h)
            minima = np.minimum(minima, [sig[key][i] for key, i in min_layout])
            series.offer(k, t, np.array([sig[key][i] for key, i in layout]))
            if k in wanted:
                states[wanted[k]] = x.copy()
            if k == steps:
                break
            if stop.requested:
                info.interrupted = stop.name
                break
            if k:
                hist_l.append(t, sig[arm, "X_l"], sig[arm, "dX_l"])
                hist_r.append(t, sig[ctrl, "X_r"], sig[ctrl, "dX_r"])
            # RK4 stages; the history reads at t + h/2 - T and t + h - T stay behind t when h <= T.
            dx2, _ = ref.evaluate(t + h / 2, x + h / 2 * dx1, hist_l, hist_r, h, t)
            dx3, _ = ref.evaluate(t + h / 2, x + h / 2 * dx2, hist_l, hist_r, h, t)
            dx4, _ = ref.evaluate(t + h, x + h * dx3, hist_l, hist_r, h, t)
            x = x + h / 6 * (dx1 + 2 * dx2 + 2 * dx3 + dx4)
            if not np.all(np.isfinite(x)):
                raise FloatingPointError("non-finite state")
            info.steps, info.time = k + 1, t + h
    except (ArithmeticError, np.linalg.LinAlgError) as exc:
        info.error = SimulationError("reference", t, f"{type(exc).__name__}: {exc}")
    bar.close()
    series.close()
    info.wall_time_s = time.perf_counter() - wall0
    times, values = series.data(len(columns))
    return info, times, values, minima


def _layout(sig: dict[tuple[str, str], np.ndarray], columns: list[Signal]) -> list[tuple[tuple[str, str], int]]:
    """Where each scalar signal is in the reference's vectors: (vector key, 0-based index)."""
    return [((c.instance, c.base), (c.index or 1) - 1) for c in columns]


def available(system: PaperSystem, columns: list[Signal]) -> list[Signal]:
    """The signals the reference can produce."""
    ref = ReferenceSystem.of(system)
    hist = History(0.0, np.zeros(3), np.zeros(3))
    _, sig = ref.evaluate(0.0, ref.x0, hist, hist, 1e-3)
    return [c for c in columns if (c.instance, c.base) in sig]
