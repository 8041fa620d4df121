"""Metrics of the human-swarm system, from a run's recorded signals (Sec. V).

The metrics read the signals of the instances that play the roles of
:class:`~hsi_cosim.paper.system.PaperSystem` and know nothing of the FMUs otherwise.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hsi_cosim.engine.master import RunView
from hsi_cosim.engine.signals import Signal
from hsi_cosim.errors import SimulationError
from hsi_cosim.paper.system import PaperSystem


class Extremes:
    """Tracks the smallest value of some signals over every communication step."""

    def __init__(self, signals: list[Signal]) -> None:
        self.signals = signals
        self.minimum = np.full(len(signals), np.inf)

    def on_start(self, view: RunView) -> None:
        self._idx = view.indices(self.signals)
        self._row = np.zeros(len(self._idx))

    def on_step(self, t: float, y: np.ndarray) -> None:
        np.minimum(self.minimum, y.take(self._idx, out=self._row, mode="clip"), out=self.minimum)

    def on_finish(self, view: RunView, error: SimulationError | None) -> None:
        pass


class ChannelStatistics:
    """Statistics of the NetworkChannel instances over every communication step (summary.json "channels").

    The delay is the age of the value the receiver holds (its effective delay); the
    counts are the channel's own outputs at the last point reached.
    """

    OUTPUTS = ("age", "T_nominal", "sent", "lost", "burst_max", "out_of_order")

    def __init__(self, channels: list[str]) -> None:
        self.channels = list(channels)
        self.signals = [Signal(c, v) for c in self.channels for v in self.OUTPUTS]
        k = len(self.channels)
        self._sum, self._max, self._last = np.zeros(2 * k), np.full(k, -np.inf), np.zeros(len(self.signals))
        self._steps = 0

    def on_start(self, view: RunView) -> None:
        idx = [view.index[s] for s in self.signals]
        width = len(self.OUTPUTS)
        self._delays = np.array([i for j, i in enumerate(idx) if j % width < 2], dtype=np.intp)  # age, T_nominal
        self._ages = np.array(idx[::width], dtype=np.intp)
        self._idx = np.array(idx, dtype=np.intp)

    def on_step(self, t: float, y: np.ndarray) -> None:
        self._sum += y[self._delays]
        np.maximum(self._max, y[self._ages], out=self._max)
        self._steps += 1
        self._y = y

    def on_finish(self, view: RunView, error: SimulationError | None) -> None:
        if self._steps:
            self._last = self._y[self._idx].copy()

    def summary(self) -> dict[str, dict[str, float]]:
        out: dict[str, dict[str, float]] = {}
        width = len(self.OUTPUTS)
        if not self._steps:  # the run ended before its first point
            return {name: {} for name in self.channels}
        for k, name in enumerate(self.channels):
            last = dict(zip(self.OUTPUTS, self._last[k * width:(k + 1) * width].tolist()))
            n = self._steps
            out[name] = {"mean_delay_s": self._sum[2 * k] / n, "max_delay_s": float(self._max[k]),
                         "mean_nominal_delay_s": self._sum[2 * k + 1] / n, "packets_sent": last["sent"],
                         "packets_lost": last["lost"], "loss_fraction": last["lost"] / max(last["sent"], 1.0),
                         "longest_burst": last["burst_max"], "out_of_order": last["out_of_order"]}
        return out


def vector(vectors: dict[str, dict[str, list[str]]], instance: str, base: str) -> list[Signal]:
    """The signals of the vector ``base`` of ``instance``, given each instance's vectors."""
    return [Signal(instance, e) for e in vectors[instance][base]]


def recorded(system: PaperSystem, vectors: dict[str, dict[str, list[str]]]) -> list[Signal]:
    """The signals the figures and metrics need."""
    roles = system.roles
    return (vector(vectors, roles["master_arm"], "X_l") + vector(vectors, roles["swarm_controller"], "X_r")
            + vector(vectors, roles["swarm"], "q_r"))


def minimum_signals(system: PaperSystem, vectors: dict[str, dict[str, list[str]]]) -> list[Signal]:
    """The distances whose smallest value over the run the summary reports."""
    ctrl = system.roles["swarm_controller"]
    return vector(vectors, ctrl, "d_obstacle_min") + vector(vectors, ctrl, "d_robot_min")


def columns(signals: list[Signal], instance: str, base: str) -> list[int]:
    """Positions of the elements of ``instance.base`` among ``signals``."""
    return [i for i, s in enumerate(signals) if s.instance == instance and s.base == base]


@dataclass(frozen=True)
class Trajectory:
    """The paper's signals over the recorded times, taken from the results once for the metrics and figures.

    t (k); X_l, X_r (k x m); error = alpha X_l - X_r (k x m); P, the robot positions (k x n x r).
    """

    t: np.ndarray
    X_l: np.ndarray
    X_r: np.ndarray
    error: np.ndarray
    P: np.ndarray

    @classmethod
    def of(cls, system: PaperSystem, times: np.ndarray, signals: list[Signal], values: np.ndarray) -> Trajectory:
        roles = system.roles
        X_l = values[:, columns(signals, roles["master_arm"], "X_l")]
        X_r = values[:, columns(signals, roles["swarm_controller"], "X_r")]
        P = values[:, columns(signals, roles["swarm"], "q_r")].reshape(len(values), -1, system.dims)
        return cls(times, X_l, X_r, system.alpha * X_l - X_r, P)

    def rows(self, keep: np.ndarray) -> Trajectory:
        """The trajectory at the rows ``keep`` (a boolean mask or indices)."""
        return Trajectory(self.t[keep], self.X_l[keep], self.X_r[keep], self.error[keep], self.P[keep])


def summary_metrics(system: PaperSystem, trajectory: Trajectory, minima: np.ndarray, stop_time: float) -> dict:
    """The paper's figures of merit for summary.json."""
    times, err = trajectory.t, trajectory.error
    out: dict = {"tracking_error_final": err[-1].tolist(), "tracking_error_final_time": float(times[-1])}
    segments = system.segments
    ends = [t for t, _ in segments[1:]] + ([stop_time] if segments else [])
    at = {}
    for t_end in ends:
        k = int(np.searchsorted(times, t_end + 1e-9, side="right")) - 1
        if k >= 0 and abs(times[k] - t_end) < 1e-6 * max(1.0, t_end):
            at[f"{t_end:g}"] = err[k].tolist()
    out["tracking_error_at"] = at
    n_o = len(system.R_o)
    out["min_obstacle_distance"] = [
        {"centre": system.centres[j].tolist(), "R_o": float(system.R_o[j]), "r_o": float(system.r_o[j]),
         "min_distance": float(minima[j])} for j in range(n_o)]
    out["min_inter_robot_distance"] = float(minima[n_o])
    out["collision_radius"] = system.r_c
    return out


def paper_checks(summary: dict) -> dict[str, bool]:
    """The claims of Sec. V, evaluated on a summary (see the README)."""
    at = summary.get("tracking_error_at", {})
    final = summary.get("tracking_error_final", [np.inf])
    obstacles = summary.get("min_obstacle_distance", [])
    largest = max(obstacles, key=lambda o: o["R_o"]) if obstacles else None
    return {
        "tracking_below_0.2_at_segment_ends": bool(at) and all(max(map(abs, e)) < 0.2 for e in at.values()),
        "tracking_below_0.05_at_stop": max(map(abs, final)) < 0.05,
        "no_robot_within_r_o": all(o["min_distance"] > o["r_o"] for o in obstacles),
        "a_robot_entered_largest_R_o": largest is not None and largest["min_distance"] < largest["R_o"],
        "no_collision": summary.get("min_inter_robot_distance", 0.0) > summary.get("collision_radius", np.inf),
    }
