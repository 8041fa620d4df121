"""Metrics of the human-swarm system, from a run's recorded signals (Sec. V).

The scenario's ``analysis`` block names which instance plays which role
(master_arm, swarm_controller, swarm, human); the metrics read the signals and
parameters of those instances and know nothing of the FMUs otherwise.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from hsi_cosim.errors import SimulationError
from hsi_cosim.master import CoSimulation
from hsi_cosim.scenario import Scenario


class Extremes:
    """Tracks the smallest value of some signals over every communication step."""

    def __init__(self, signals: list[str]) -> None:
        self.signals = signals
        self.minimum = np.full(len(signals), np.inf)

    def on_start(self, sim: CoSimulation) -> None:
        self._idx = np.array([sim.index[s] for s in self.signals], dtype=np.intp)

    def on_step(self, t: float, y: np.ndarray) -> None:
        np.minimum(self.minimum, y[self._idx], out=self.minimum)

    def on_finish(self, sim: CoSimulation, error: SimulationError | None) -> None:
        pass


@dataclass
class HumanSwarmRoles:
    """Instances by role, with the parameters the metrics need."""

    master_arm: str
    swarm_controller: str
    swarm: str
    human: str | None
    alpha: float
    dims: int
    centres: np.ndarray
    R_o: np.ndarray
    r_o: np.ndarray
    r_c: float
    segments: list[tuple[float, list[float]]]

    @classmethod
    def from_scenario(cls, sc: Scenario) -> HumanSwarmRoles | None:
        roles = sc.analysis
        if not all(k in roles for k in ("master_arm", "swarm_controller", "swarm")):
            return None
        ctrl = roles["swarm_controller"]
        dims = int(_structural(sc, ctrl, "dims"))
        segments = []
        if "human" in roles:
            from components.human import parse_schedule

            segments = [(t, x.tolist()) for t, x in parse_schedule(sc.parameter(roles["human"], "schedule"))]
        return cls(roles["master_arm"], ctrl, roles["swarm"], roles.get("human"),
                   float(sc.parameter(ctrl, "alpha")), dims,
                   np.array(sc.parameter(ctrl, "obstacle_centre"), dtype=float).reshape(-1, dims),
                   np.atleast_1d(np.array(sc.parameter(ctrl, "R_o"), dtype=float)),
                   np.atleast_1d(np.array(sc.parameter(ctrl, "r_o"), dtype=float)),
                   float(sc.parameter(ctrl, "r_c")), segments)

    def recorded(self, sim_vectors: dict[str, list[str]]) -> list[tuple[str, str]]:
        """(instance, scalar) signals the figures and metrics need, given each instance's vectors."""
        need = [(self.master_arm, "X_l"), (self.swarm_controller, "X_r"), (self.swarm, "q_r")]
        return [(inst, e) for inst, base in need for e in sim_vectors[inst][base]]

    def minimum_signals(self, ctrl_vectors: dict[str, list[str]]) -> list[str]:
        names = ctrl_vectors["d_obstacle_min"] + ctrl_vectors["d_robot_min"]
        return [f"{self.swarm_controller}.{n}" for n in names]


def _structural(sc: Scenario, inst: str, name: str) -> int:
    from hsi_cosim.fmu import variables

    setup = next(s for s in sc.instances if s.name == inst)
    return int(variables(setup.path)[name].start)


def columns(cols: list[str], inst: str, base: str) -> list[int]:
    prefix = f"{inst}.{base}["
    return [i for i, c in enumerate(cols) if c.startswith(prefix)]


def tracking_error(roles: HumanSwarmRoles, cols: list[str], values: np.ndarray) -> np.ndarray:
    """alpha X_l - X_r over the recorded times (k x m)."""
    X_l = values[:, columns(cols, roles.master_arm, "X_l")]
    X_r = values[:, columns(cols, roles.swarm_controller, "X_r")]
    return roles.alpha * X_l - X_r


def robot_positions(roles: HumanSwarmRoles, cols: list[str], values: np.ndarray) -> np.ndarray:
    """Robot positions over the recorded times (k x n x r)."""
    q = values[:, columns(cols, roles.swarm, "q_r")]
    return q.reshape(len(values), -1, roles.dims)


def summary_metrics(roles: HumanSwarmRoles, times: np.ndarray, cols: list[str], values: np.ndarray,
                    minima: np.ndarray, stop_time: float) -> dict:
    """The paper's figures of merit for summary.json."""
    err = tracking_error(roles, cols, values)
    out: dict = {"tracking_error_final": err[-1].tolist(), "tracking_error_final_time": float(times[-1])}
    ends = [t for t, _ in roles.segments[1:]] + ([stop_time] if roles.segments else [])
    at = {}
    for t_end in ends:
        k = int(np.searchsorted(times, t_end + 1e-9, side="right")) - 1
        if k >= 0 and abs(times[k] - t_end) < 1e-6 * max(1.0, t_end):
            at[f"{t_end:g}"] = err[k].tolist()
    out["tracking_error_at"] = at
    mins = minima
    n_o = len(roles.R_o)
    out["min_obstacle_distance"] = [
        {"centre": roles.centres[j].tolist(), "R_o": float(roles.R_o[j]), "r_o": float(roles.r_o[j]),
         "min_distance": float(mins[j])} for j in range(n_o)]
    out["min_inter_robot_distance"] = float(mins[n_o])
    out["collision_radius"] = roles.r_c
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
