"""Task functions of the swarm, Sec. IV.

Teleoperation tasks (Sec. IV-A) map q_r (rn, robot-major) to X_r = f_r(q_r) (m)
with Jacobian J_r (m x rn), eqs. (5)-(6), (20)-(22). Autonomous tasks
(Sec. IV-B) are scalar auxiliary functions f_a(q_r) whose negative gradient is
Psi_s, projected into the null space of J_r, eq. (8).

Errata applied (model_equations.md section 3): the obstacle gradient is the
exact gradient of (24) times a weight (the paper's printed form is weight
R_o^2 - r_o^2); inside d <= r_o the gradient is zero, as the paper sets it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

_AXES = {"x": 0, "y": 1, "z": 2}


def parse_tasks(spec: str, r: int) -> list[tuple[str, int]]:
    """Parse a teleoperation task list such as "mean_x mean_y variance".

    Each entry is ``mean_<j>`` (centroid of coordinate j, eq. (20); j is 1..r or
    x/y/z) or ``variance`` (eq. (22)). Entries are separated by spaces or commas.
    Returns (kind, coordinate index) pairs; raises ValueError naming a bad entry.
    """
    tasks: list[tuple[str, int]] = []
    for word in spec.replace(",", " ").split():
        if word == "variance":
            tasks.append(("variance", -1))
            continue
        if word.startswith("mean_"):
            axis = word[5:]
            j = _AXES.get(axis, int(axis) - 1 if axis.isdigit() else -1)
            if 0 <= j < r:
                tasks.append(("mean", j))
                continue
        raise ValueError(f"unknown task {word!r}: expected mean_1..mean_{r} (or mean_x/y/z) or variance")
    return tasks


def f_r(q: np.ndarray, tasks: list[tuple[str, int]], r: int) -> np.ndarray:
    """Teleoperation task values X_r = f_r(q_r), eqs. (20) and (22)."""
    P = q.reshape(-1, r)
    mean = P.mean(axis=0)
    var = np.sum((P - mean) ** 2) / q.size
    return np.array([mean[j] if kind == "mean" else var for kind, j in tasks])


def J_r(q: np.ndarray, tasks: list[tuple[str, int]], r: int) -> np.ndarray:
    """Task Jacobian J_r = df_r/dq_r (m x rn), eqs. (6), (21) and the gradient of (22)."""
    P = q.reshape(-1, r)
    n = P.shape[0]
    J = np.zeros((len(tasks), q.size))
    dvar = (2.0 / q.size) * (P - P.mean(axis=0)).ravel()
    for row, (kind, j) in enumerate(tasks):
        if kind == "mean":
            J[row, j::r] = 1.0 / n
        else:
            J[row] = dvar
    return J


def pinv_apply(J: np.ndarray, x: np.ndarray) -> np.ndarray:
    """J^+ x with J^+ = J^T (J J^T)^-1 (eq. (8)); raises if J loses row rank."""
    return J.T @ np.linalg.solve(J @ J.T, x)


def null_project(J: np.ndarray, psi: np.ndarray) -> np.ndarray:
    """(I - J^+ J) psi, the null-space projection of eq. (8)."""
    return psi - pinv_apply(J, J @ psi)


def avoidance_value(d2: np.ndarray, R: float, r_safe: float) -> np.ndarray:
    """Summand of (24): (min{0, (d^2 - R^2)/(d^2 - r^2)})^2, zero for d <= r and d >= R."""
    inside = (d2 < R * R) & (d2 > r_safe * r_safe)
    ratio = np.where(inside, (d2 - R * R) / np.where(inside, d2 - r_safe * r_safe, 1.0), 0.0)
    return ratio**2


def avoidance_coefficient(d2: np.ndarray, R: float, r_safe: float) -> np.ndarray:
    """Scalar factor k(d) of the exact gradient of (24): d/dq_i = k(d) (q_i - q_o).

    k = 4 (R^2 - r^2)(d^2 - R^2)/(d^2 - r^2)^3 for r < d < R, else 0 (never inf).
    """
    inside = (d2 < R * R) & (d2 > r_safe * r_safe)
    den = np.where(inside, d2 - r_safe * r_safe, 1.0)
    return np.where(inside, 4.0 * (R * R - r_safe * r_safe) * (d2 - R * R) / den**3, 0.0)


@dataclass
class AutonomousTasks:
    """Weighted sum f_a of the autonomous tasks of Sec. IV-B; Psi_s = -grad f_a.

    Attributes
    ----------
    r : coordinates per robot.
    w_spread : weight of the inter-robot spread (23).
    centres : obstacle centres (n_o x r); R_o, r_o, w_o : per obstacle (24).
    R_c, r_c, w_c : inter-robot collision avoidance, (24) with d(i, j).
    """

    r: int
    w_spread: float
    centres: np.ndarray
    R_o: np.ndarray
    r_o: np.ndarray
    w_o: np.ndarray
    R_c: float
    r_c: float
    w_c: float

    def _pairs(self, P: np.ndarray) -> tuple[np.ndarray, np.ndarray]:
        diff = P[:, None, :] - P[None, :, :]
        return diff, np.einsum("ijk,ijk->ij", diff, diff)

    def value(self, q: np.ndarray) -> float:
        """f_a(q_r)."""
        P = q.reshape(-1, self.r)
        n = P.shape[0]
        _, d2 = self._pairs(P)
        iu = np.triu_indices(n, 1)
        f = -self.w_spread * 2.0 / (n * (n - 1)) * np.sum(np.sqrt(d2[iu]))  # (23)
        f += self.w_c * np.sum(avoidance_value(d2[iu], self.R_c, self.r_c))
        for o, R, rs, w in zip(self.centres, self.R_o, self.r_o, self.w_o):
            do2 = np.sum((P - o) ** 2, axis=1)
            f += w * np.sum(avoidance_value(do2, R, rs))  # (24)
        return float(f)

    def gradient(self, q: np.ndarray) -> np.ndarray:
        """df_a/dq_r (rn); Psi_s is its negative."""
        P = q.reshape(-1, self.r)
        n = P.shape[0]
        diff, d2 = self._pairs(P)
        d = np.sqrt(d2)
        inv_d = np.divide(1.0, d, out=np.zeros_like(d), where=d > 0.0)
        # (23): d/dq_i of -2/(n(n-1)) sum_{i<j} d(i,j); coincident robots contribute 0.
        G = -self.w_spread * 2.0 / (n * (n - 1)) * np.einsum("ij,ijk->ik", inv_d, diff)
        if self.w_c != 0.0:
            k = avoidance_coefficient(d2, self.R_c, self.r_c)
            np.fill_diagonal(k, 0.0)
            G += self.w_c * np.einsum("ij,ijk->ik", k, diff)
        for o, R, rs, w in zip(self.centres, self.R_o, self.r_o, self.w_o):
            rel = P - o
            k = avoidance_coefficient(np.einsum("ij,ij->i", rel, rel), R, rs)
            G += w * k[:, None] * rel
        return G.ravel()

    def obstacle_distances(self, q: np.ndarray) -> np.ndarray:
        """Smallest robot distance to each obstacle's centre (n_o)."""
        P = q.reshape(-1, self.r)
        if len(self.centres) == 0:
            return np.zeros(0)
        rel = P[None, :, :] - np.asarray(self.centres)[:, None, :]
        return np.sqrt(np.min(np.sum(rel**2, axis=2), axis=1))

    def min_robot_distance(self, q: np.ndarray) -> float:
        """Smallest distance between two robots."""
        P = q.reshape(-1, self.r)
        _, d2 = self._pairs(P)
        iu = np.triu_indices(P.shape[0], 1)
        return float(np.sqrt(np.min(d2[iu])))
