"""The storage functional V(t) of eq. (14), W(t) = V(t) - E(t) of eq. (19), E(t) = alpha int_0^t F_l^T p_l.

    V = alpha/2 (s_l^T M_l s_l + Theta~_l^T Gamma_l^-1 Theta~_l + k_t k_d e_l^T e_l)
      + 1/(2 alpha) (s_r^T M_r s_r + Theta~_r^T Gamma_r^-1 Theta~_r + k_t k_d e_r^T e_r)
      + alpha k_d/2 int_{t-T_l}^t |dX_l|^2 + k_d/(2 alpha) int_{t-T_r}^t |dX_r|^2

with Theta~ = Theta_hat - Theta (the true parameters, which the simulation
knows). Theorem 3.1: with F_l = F_r = 0, V is non-increasing. Corollary 3.2:
with a passive human, W (V plus the supplied energy, constants dropped) is
non-increasing. E is the energy the human has supplied: the passivity condition (18)
asks it to stay below a constant (alpha c_l^2); a non-passive operator (negative
damping, a force independent of the motion) makes it grow without bound, and V
with it, while W still does not rise (the energy balance holds whatever the
human does). The integrals use the trapezoidal rule on the communication
points; before t0 |dX|^2 keeps its initial value (the constant history).
"""
from __future__ import annotations

import bisect
from dataclasses import dataclass

import numpy as np

from components import phantom_omni as omni
from hsi_cosim.engine.master import RunView
from hsi_cosim.engine.observers import SampledSeries
from hsi_cosim.engine.signals import Signal
from hsi_cosim.errors import InputError, SimulationError
from hsi_cosim.paper.system import MODELS, PaperSystem

SIGNALS = {  # role -> variables read every step
    "master_arm": ("q_l", "dX_l"),
    "master_controller": ("s_l", "e_l", "p_l", "Theta_hat_l"),
    "swarm_controller": ("s_r", "e_r", "dX_r", "Theta_hat_r"),
    "human": ("F_l",),
}


@dataclass
class StorageParameters:
    alpha: float
    k_t: float
    k_d: float
    Gamma_l: np.ndarray
    Gamma_r: np.ndarray
    theta_l: np.ndarray
    theta_r: np.ndarray
    m_coord: np.ndarray
    T_l: float
    T_r: float

    @classmethod
    def of(cls, system: PaperSystem) -> StorageParameters:
        system.require(*MODELS, what="the storage functional (14)")
        ml, sl = system.master_law, system.swarm_law
        if (ml.alpha, ml.k_t, ml.k_d) != (sl.alpha, sl.k_t, sl.k_d):
            raise InputError(system.source, "instances", "eq. (14) needs the same alpha, k_t and k_d on both sides")
        return cls(ml.alpha, ml.k_t, ml.k_d, ml.Gamma, sl.Gamma, system.arm.theta_l, system.theta_r(),
                   np.repeat(system.plant.m, system.dims), system.T_l, system.T_r)

    def point_terms(self, q_l, s_l, e_l, th_l, s_r, e_r, th_r) -> float:
        """The terms of (14) that depend on the present only."""
        a, kk = self.alpha, self.k_t * self.k_d
        tl, tr = th_l - self.theta_l, th_r - self.theta_r
        master = s_l @ omni.M_l(q_l, self.theta_l) @ s_l + tl @ (tl / self.Gamma_l) + kk * e_l @ e_l
        remote = s_r @ (self.m_coord * s_r) + tr @ (tr / self.Gamma_r) + kk * e_r @ e_r
        return 0.5 * a * master + 0.5 / a * remote


class WindowIntegral:
    """int_{t-T}^t g from samples g(t_k) (trapezoidal), with g constant before the first sample."""

    def __init__(self, T: float) -> None:
        self.T, self.t, self.cum = T, [], []

    def add(self, t: float, g: float) -> float:
        if not self.t:
            self.g0, self.t, self.cum = g, [t], [0.0]
        else:
            self.cum.append(self.cum[-1] + 0.5 * (t - self.t[-1]) * (g + self._g))
            self.t.append(t)
        self._g = g
        return self.cum[-1] - self._cumulative(t - self.T)

    def _cumulative(self, tau: float) -> float:
        t, cum = self.t, self.cum
        if tau <= t[0]:
            return self.g0 * (tau - t[0])
        j = bisect.bisect_right(t, tau) - 1  # O(log n) per step: np.interp would convert the whole history
        if j >= len(t) - 1:
            return cum[-1]
        return (cum[j + 1] - cum[j]) / (t[j + 1] - t[j]) * (tau - t[j]) + cum[j]  # np.interp's formula


class StorageObserver:
    """Computes V and W at every communication step; keeps them by the rule of SampledSeries."""

    COLUMNS = (Signal("storage", "V"), Signal("storage", "W"), Signal("storage", "E"))

    def __init__(self, system: PaperSystem, output_interval: float) -> None:
        self.p = StorageParameters.of(system)
        self.roles = system.roles
        self.interval = output_interval

    def signals(self, vectors: dict[str, dict[str, list[str]]]) -> list[Signal]:
        out = []
        for role, names in SIGNALS.items():
            inst = self.roles[role]
            out += [Signal(inst, e) for name in names for e in vectors[inst][name]]
        return out

    def on_start(self, view: RunView) -> None:
        def idx(role: str, name: str) -> np.ndarray:
            inst = self.roles[role]
            return np.array([i for sig, i in view.index.items() if sig.instance == inst and sig.base == name],
                            dtype=np.intp)

        self.idx = {name: idx(role, name) for role, names in SIGNALS.items() for name in names}
        self.series = SampledSeries.for_interval(self.interval, view.experiment.step)
        self.win_l, self.win_r = WindowIntegral(self.p.T_l), WindowIntegral(self.p.T_r)
        self.supplied, self._last = 0.0, None
        self.max_rise = {"V": 0.0, "W": 0.0}  # largest rise between two communication points
        self._prev: tuple[float, float] | None = None
        self._k = 0

    def on_step(self, t: float, y: np.ndarray) -> None:
        g = {name: y[i] for name, i in self.idx.items()}
        p = self.p
        V = p.point_terms(g["q_l"], g["s_l"], g["e_l"], g["Theta_hat_l"], g["s_r"], g["e_r"], g["Theta_hat_r"])
        V += p.alpha * p.k_d / 2 * self.win_l.add(t, float(g["dX_l"] @ g["dX_l"]))
        V += p.k_d / (2 * p.alpha) * self.win_r.add(t, float(g["dX_r"] @ g["dX_r"]))
        power = float(g["F_l"] @ g["p_l"])
        if self._last is not None:
            self.supplied += 0.5 * (t - self._last[0]) * (power + self._last[1])
        self._last = (t, power)
        W = V - p.alpha * self.supplied
        if self._prev is not None:
            self.max_rise["V"] = max(self.max_rise["V"], V - self._prev[0])
            self.max_rise["W"] = max(self.max_rise["W"], W - self._prev[1])
        self._prev = (V, W)
        self.series.offer(self._k, t, np.array([V, W, p.alpha * self.supplied]))
        self._k += 1

    def on_finish(self, view: RunView, error: SimulationError | None) -> None:
        self.series.close()

    def data(self) -> tuple[np.ndarray, np.ndarray]:
        """(times, [V, W, E] per row); empty if the run never started."""
        if not hasattr(self, "series"):
            return np.zeros(0), np.zeros((0, 3))
        return self.series.data(3)
