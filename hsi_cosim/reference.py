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
from components.controllers import MasterLaw, SwarmLaw
from components.human import HumanOperator, parse_schedule
from components.tasks import AutonomousTasks, J_r, distances, f_r, parse_tasks
from hsi_cosim.errors import InputError, SimulationError
from hsi_cosim.fmu import variables
from hsi_cosim.master import RunInfo
from hsi_cosim.scenario import Scenario

ROLES = ("human", "master_arm", "master_controller", "swarm_controller", "swarm")
_PHYSICAL = ("m1", "m2", "m3", "l1", "l2", "I1x", "I1y", "I1z", "I2x", "I2y", "I2z", "I3x", "I3y", "I3z", "g")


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
    """The scenario's blocks as plain models, with its instance names for the result columns."""

    names: dict[str, str]
    human: HumanOperator
    th_l: np.ndarray
    l1: float
    l2: float
    master: MasterLaw
    swarm_law: SwarmLaw
    m: np.ndarray
    c: np.ndarray
    r: int
    T_l: float
    T_r: float
    x0: np.ndarray

    @classmethod
    def from_scenario(cls, sc: Scenario) -> ReferenceSystem:
        roles = sc.analysis
        missing = [r for r in ROLES if r not in roles]
        if missing:
            raise InputError(sc.source, "analysis", f"the reference needs the roles {', '.join(missing)}")
        types = {role: sc.fmu_types[roles[role]] for role in ROLES}
        expected = {"human": "HumanOperator", "master_arm": "MasterArm", "master_controller": "MasterController",
                    "swarm_controller": "SwarmController", "swarm": "SwarmPlant"}
        for role, t in types.items():
            if t != expected[role]:
                raise InputError(sc.source, f"analysis.{role}", f"the reference models {expected[role]}, got {t}")

        def par(role: str, name: str):  # noqa: ANN202
            return sc.parameter(roles[role], name)

        def vec(role: str, name: str) -> np.ndarray:
            return np.atleast_1d(np.array(par(role, name), dtype=float))

        arm = omni.OmniParameters(**{k: float(par("master_arm", k)) for k in _PHYSICAL})
        ctrl_path = next(s.path for s in sc.instances if s.name == roles["swarm_controller"])
        n, r = (int(variables(ctrl_path)[k].start) for k in ("robots", "dims"))
        human = HumanOperator(float(par("human", "K")), float(par("human", "B")),
                              parse_schedule(par("human", "schedule")))
        master = MasterLaw(*(float(par("master_controller", k)) for k in ("alpha", "k_t", "k_s", "k_p", "k_d")),
                           vec("master_controller", "Gamma_l"), float(par("master_controller", "l1")),
                           float(par("master_controller", "l2")))
        auto = AutonomousTasks(r, float(par("swarm_controller", "w_spread")),
                               vec("swarm_controller", "obstacle_centre").reshape(-1, r),
                               vec("swarm_controller", "R_o"), vec("swarm_controller", "r_o"),
                               vec("swarm_controller", "w_o"), float(par("swarm_controller", "R_c")),
                               float(par("swarm_controller", "r_c")), float(par("swarm_controller", "w_c")))
        law = SwarmLaw(*(float(par("swarm_controller", k)) for k in ("alpha", "k_t", "k_s", "k_p", "k_d")),
                       vec("swarm_controller", "Gamma_r"), parse_tasks(par("swarm_controller", "tasks"), r), r, auto)
        delays = [float(par(role, "T")) if role in roles else 0.0 for role in ("delay_l2r", "delay_r2l")]
        x0 = np.concatenate([vec("master_arm", "q_l_0"), vec("master_arm", "dq_l_0"),
                             vec("master_controller", "Theta_hat_l_0"), vec("swarm", "q_r_0"),
                             vec("swarm", "dq_r_0"), vec("swarm_controller", "Theta_hat_r_0")])
        return cls(dict(roles), human, omni.theta_l(arm), arm.l1, arm.l2, master, law,
                   vec("swarm", "m"), vec("swarm", "c"), r, delays[0], delays[1], x0)

    def split(self, x: np.ndarray) -> tuple[np.ndarray, ...]:
        rn = (x.size - 14) // 4
        i = np.cumsum([3, 3, 8, rn, rn])
        return tuple(np.split(x, i))

    def evaluate(self, t: float, x: np.ndarray, hist_l: History, hist_r: History, h: float
                 ) -> tuple[np.ndarray, dict[str, np.ndarray]]:
        """dx/dt and every signal at (t, x)."""
        q_l, dq_l, th_l, q_r, dq_r, th_r = self.split(x)
        J_l = omni.J_l(q_l, self.l1, self.l2)
        X_l, dX_l = omni.f_l(q_l, self.l1, self.l2), J_l @ dq_l
        X_l_d, dX_l_d = (X_l, dX_l) if self.T_l == 0 else hist_l.at(t - self.T_l, h)
        law = self.swarm_law
        if self.T_r == 0:
            X_r_d, dX_r_d = f_r(q_r, law.tasks, self.r), J_r(q_r, law.tasks, self.r) @ dq_r
        else:
            X_r_d, dX_r_d = hist_r.at(t - self.T_r, h)
        F_l = self.human.force(t, X_l, dX_l)
        ml = self.master.evaluate(q_l, dq_l, X_r_d, dX_r_d, th_l)
        sr = law.evaluate(q_r, dq_r, X_l_d, dX_l_d, th_r)
        dx_arm = omni.state_derivative(x[:6], ml.u, F_l, self.th_l, self.l1, self.l2)
        ddq_r = swarm.acceleration(dq_r, sr.u, np.repeat(self.m, self.r), np.repeat(self.c, self.r))
        d_obstacle, d_robot = distances(sr.d2, sr.do2)
        n = self.names
        signals = {
            f"{n['master_arm']}.q_l": q_l, f"{n['master_arm']}.dq_l": dq_l,
            f"{n['master_arm']}.X_l": X_l, f"{n['master_arm']}.dX_l": dX_l, f"{n['human']}.F_l": F_l,
            f"{n['master_controller']}.u_l": ml.u, f"{n['master_controller']}.e_l": ml.e,
            f"{n['master_controller']}.s_l": ml.s, f"{n['master_controller']}.p_l": ml.p,
            f"{n['master_controller']}.Theta_hat_l": th_l,
            f"{n['swarm']}.q_r": q_r, f"{n['swarm']}.dq_r": dq_r,
            f"{n['swarm_controller']}.u_r": sr.u, f"{n['swarm_controller']}.X_r": sr.X,
            f"{n['swarm_controller']}.dX_r": sr.dX, f"{n['swarm_controller']}.e_r": sr.e,
            f"{n['swarm_controller']}.s_r": sr.s, f"{n['swarm_controller']}.p_r": sr.p,
            f"{n['swarm_controller']}.Theta_hat_r": th_r,
            f"{n['swarm_controller']}.d_obstacle_min": d_obstacle,
            f"{n['swarm_controller']}.d_robot_min": np.array([d_robot]),
        }
        return np.concatenate([dx_arm, ml.dtheta, dq_r, ddq_r, sr.dtheta]), signals


def simulate_reference(sc: Scenario, h: float, columns: list[str], output_interval: float,
                       minimum: list[str] = ()) -> tuple[RunInfo, np.ndarray, np.ndarray, np.ndarray]:
    """Integrate the reference with RK4 step h; record ``columns`` (scalar names) every output_interval.

    Returns (info, times, values, minima of the ``minimum`` columns over every step).
    """
    system = ReferenceSystem.from_scenario(sc)
    exp = sc.experiment
    t0, steps = exp.start_time, int(round((exp.stop_time - exp.start_time) / h))
    every = max(1, int(round(output_interval / h)))
    x = system.x0.copy()
    hist_l = History(t0, np.zeros(3), np.zeros(3))
    hist_r = History(t0, np.zeros(3), np.zeros(3))
    _, sig = system.evaluate(t0, x, hist_l, hist_r, h)
    m = system.names
    hist_l = History(t0, sig[f"{m['master_arm']}.X_l"], sig[f"{m['master_arm']}.dX_l"])
    hist_r = History(t0, sig[f"{m['swarm_controller']}.X_r"], sig[f"{m['swarm_controller']}.dX_r"])
    layout = _layout(sig, columns)
    min_layout = _layout(sig, list(minimum))
    times, rows, minima = [], [], np.full(len(minimum), np.inf)
    info = RunInfo()
    wall0 = time.perf_counter()
    t = t0
    try:
        for k in range(steps + 1):
            t = t0 + k * h
            dx1, sig = system.evaluate(t, x, hist_l, hist_r, h)
            flat = {name: sig[base][i] for name, (base, i) in layout.items()}
            minima = np.minimum(minima, [sig[base][i] for base, i in min_layout.values()])
            if k % every == 0 or k == steps:
                times.append(t)
                rows.append([flat[c] for c in columns])
            if k == steps:
                break
            if k:
                hist_l.append(t, sig[f"{m['master_arm']}.X_l"], sig[f"{m['master_arm']}.dX_l"])
                hist_r.append(t, sig[f"{m['swarm_controller']}.X_r"], sig[f"{m['swarm_controller']}.dX_r"])
            # RK4 stages; the history reads at t + h/2 - T and t + h - T stay behind t when h <= T.
            dx2, _ = system.evaluate(t + h / 2, x + h / 2 * dx1, hist_l, hist_r, h)
            dx3, _ = system.evaluate(t + h / 2, x + h / 2 * dx2, hist_l, hist_r, h)
            dx4, _ = system.evaluate(t + h, x + h * dx3, hist_l, hist_r, h)
            x = x + h / 6 * (dx1 + 2 * dx2 + 2 * dx3 + dx4)
            if not np.all(np.isfinite(x)):
                raise FloatingPointError("non-finite state")
            info.steps, info.time = k + 1, t + h
    except (ArithmeticError, np.linalg.LinAlgError) as exc:
        info.error = SimulationError("reference", t, f"{type(exc).__name__}: {exc}")
    info.wall_time_s = time.perf_counter() - wall0
    return info, np.array(times), np.array(rows).reshape(len(times), len(columns)), minima


def _layout(sig: dict[str, np.ndarray], columns: list[str]) -> dict[str, tuple[str, int]]:
    """Map "inst.var[i]" (or "inst.var") to (signal key, index)."""
    out = {}
    for c in columns:
        base, _, idx = c.partition("[")
        if base not in sig:
            continue
        out[c] = (base, int(idx.rstrip("]")) - 1 if idx else 0)
    return out


def available(sc: Scenario, columns: list[str]) -> list[str]:
    """The columns the reference can produce."""
    system = ReferenceSystem.from_scenario(sc)
    h = sc.experiment.step
    hist = History(0.0, np.zeros(3), np.zeros(3))
    _, sig = system.evaluate(sc.experiment.start_time, system.x0, hist, hist, h)
    return [c for c in columns if c in _layout(sig, [c])]
