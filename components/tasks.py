"""Task functions of the swarm, Sec. IV.

Teleoperation tasks (Sec. IV-A) map q_r (rn, robot-major) to X_r = f_r(q_r) (m)
with Jacobian J_r (m x rn), eqs. (5)-(6), (20)-(22). Autonomous tasks
(Sec. IV-B) are scalar auxiliary functions f_a(q_r) whose negative gradient is
Psi_s, projected into the null space of J_r, eq. (8).

Errata applied (docs/model.md, section 7): the obstacle gradient is the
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


def teleoperation(q: np.ndarray, dq: np.ndarray, tasks: list[tuple[str, int]], r: int
                  ) -> tuple[np.ndarray, np.ndarray, np.ndarray]:
    """X_r = f_r(q_r) (20), (22), its Jacobian J_r (6), (21) and d/dt J_r along dq_r, in one pass.

    The centroid rows of J_r are constant (1/n on coordinate j); the variance row is
    2 (q - mean)/(rn), so its rate is 2 (dq - mean dq)/(rn).
    """
    m, rn = len(tasks), q.size
    n = rn // r
    D = (q.reshape(n, r) - q.reshape(n, r).sum(axis=0) / n).ravel()
    dD = (dq.reshape(n, r) - dq.reshape(n, r).sum(axis=0) / n).ravel()
    X, J, dJ = np.empty(m), np.zeros((m, rn)), np.zeros((m, rn))
    for row, (kind, j) in enumerate(tasks):
        if kind == "mean":
            X[row] = q[j::r].sum() / n
            J[row, j::r] = 1.0 / n
        else:
            X[row] = D @ D / rn
            J[row] = (2.0 / rn) * D
            dJ[row] = (2.0 / rn) * dD
    return X, J, dJ


def f_r(q: np.ndarray, tasks: list[tuple[str, int]], r: int) -> np.ndarray:
    """Teleoperation task values X_r = f_r(q_r), eqs. (20) and (22)."""
    return teleoperation(q, np.zeros_like(q), tasks, r)[0]


def J_r(q: np.ndarray, tasks: list[tuple[str, int]], r: int) -> np.ndarray:
    """Task Jacobian J_r = df_r/dq_r (m x rn), eqs. (6), (21) and the gradient of (22)."""
    return teleoperation(q, np.zeros_like(q), tasks, r)[1]


def dJ_r(dq: np.ndarray, tasks: list[tuple[str, int]], r: int) -> np.ndarray:
    """d/dt J_r along dq_r: zero for the centroid rows, 2 (dq - mean dq)/(rn) for the variance row."""
    return teleoperation(dq, dq, tasks, r)[2]


# det(J J^T) at most this times the product of its diagonal (Hadamard's bound, so the ratio is in [0, 1]): J is
# treated as rank deficient. Scale-free; coincident robots give exactly 0 (the variance row of J_r vanishes).
RANK_TOL = 1e-12
BLOCK = 128  # rows of the pair sums per block in AutonomousTasks.evaluate: memory O(BLOCK n), never n x n


def gram_inverse(A: np.ndarray) -> np.ndarray:
    """(J J^T)^-1 of eq. (8) for A = J J^T; where J loses row rank, the pseudo-inverse A^+ (so J^T A^+ = J^+).

    A host that starts every connector at 0 (FMPy's simulate_ssp) hands the swarm controller all robots at
    the origin for its first step; there the variance task has no gradient and the minimum-norm solution
    keeps the law finite.
    """
    if np.linalg.det(A) > RANK_TOL * np.prod(np.diag(A)):
        return np.linalg.inv(A)
    return np.linalg.pinv(A, hermitian=True)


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


def avoidance_coefficients(d2: np.ndarray, R: np.ndarray | float, r_safe: np.ndarray | float
                           ) -> tuple[np.ndarray, np.ndarray]:
    """k(u) and dk/du, u = d^2, of the exact gradient of (24): d/dq_i = k(u) (q_i - q_o).

    k = 4 (R^2 - r^2)(u - R^2)/(u - r^2)^3 and dk/du = 4 (R^2 - r^2)(3 R^2 - 2 u - r^2)/(u - r^2)^4
    for r < d < R; both are 0 elsewhere (never inf: the paper sets the gradient to 0 for d <= r).
    """
    R2, r2 = np.asarray(R) ** 2, np.asarray(r_safe) ** 2
    inside = (d2 < R2) & (d2 > r2)
    den = np.where(inside, d2 - r2, 1.0)
    c = 4.0 * (R2 - r2)
    k = np.where(inside, c * (d2 - R2) / den**3, 0.0)
    dk = np.where(inside, c * (3.0 * R2 - 2.0 * d2 - r2) / den**4, 0.0)
    return k, dk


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

    def __post_init__(self) -> None:
        self.centres = np.asarray(self.centres, dtype=float).reshape(-1, self.r)
        self.R_o, self.r_o, self.w_o = (np.asarray(a, dtype=float) for a in (self.R_o, self.r_o, self.w_o))

    def value(self, q: np.ndarray) -> float:
        """f_a(q_r)."""
        P = q.reshape(-1, self.r)
        n = P.shape[0]
        iu = np.triu_indices(n, 1)
        d2 = np.sum((P[:, None, :] - P[None, :, :]) ** 2, axis=2)[iu]
        f = -self.w_spread * 2.0 / (n * (n - 1)) * np.sum(np.sqrt(d2))  # (23)
        f += self.w_c * np.sum(avoidance_value(d2, self.R_c, self.r_c))
        for o, R, rs, w in zip(self.centres, self.R_o, self.r_o, self.w_o):
            f += w * np.sum(avoidance_value(np.sum((P - o) ** 2, axis=1), R, rs))  # (24)
        return float(f)

    def evaluate(self, P: np.ndarray, V: np.ndarray) -> tuple[np.ndarray, np.ndarray, float, np.ndarray]:
        """Gradient of f_a and its rate along the motion, at positions P and velocities V (n x r).

        Returns (G, dG, d2_min, do2): G = df_a/dq (n x r), dG = d/dt G = (Hessian of f_a) dq,
        the smallest squared robot-robot distance and the squared robot-obstacle distances do2
        (n_o x n). The pair sums run over blocks of BLOCK rows (memory O(BLOCK n), never n x n)
        and use sum_j w_ij (q_i - q_j) = (sum_j w_ij) q_i - (w q)_i, which needs no n x n x r array.
        """
        n = P.shape[0]
        G, dG = np.zeros_like(P), np.zeros_like(P)
        c = self.w_spread * 2.0 / (n * (n - 1))  # (23): grad_i = -c sum_j (q_i - q_j)/d_ij
        closest = np.inf
        for b0 in range(0, n, BLOCK):
            rows = slice(b0, min(b0 + BLOCK, n))
            diff = P[rows, None, :] - P[None, :, :]
            d2 = np.einsum("ijk,ijk->ij", diff, diff)
            dd = np.einsum("ijk,ijk->ij", diff, V[rows, None, :] - V[None, :, :])  # (d/dt d2) / 2
            d2[np.arange(d2.shape[0]), np.arange(b0, b0 + d2.shape[0])] = np.inf  # self-pairs: 1/d = 0, no band
            low = d2.min()
            closest = min(closest, low)
            if low > 0.0:
                inv_d = 1.0 / np.sqrt(d2)
            else:  # coincident robots contribute 0
                inv_d = np.divide(1.0, np.sqrt(d2), out=np.zeros_like(d2), where=d2 > 0.0)
            w, w_rate = -c * inv_d, c * inv_d**3 * dd
            if self.w_c != 0.0 and low < self.R_c**2:  # collision avoidance: (24) with d(i, j)
                k, dk = avoidance_coefficients(d2, self.R_c, self.r_c)
                w = w + self.w_c * k
                w_rate = w_rate + self.w_c * 2.0 * dk * dd
            G[rows] = w.sum(axis=1)[:, None] * P[rows] - w @ P
            dG[rows] = (w.sum(axis=1)[:, None] * V[rows] - w @ V + w_rate.sum(axis=1)[:, None] * P[rows]
                        - w_rate @ P)
        rel = P[None, :, :] - self.centres[:, None, :]
        do2 = np.einsum("onk,onk->on", rel, rel)
        if len(self.centres) and np.any(do2 < self.R_o[:, None] ** 2):  # obstacle avoidance (24)
            k, dk = avoidance_coefficients(do2, self.R_o[:, None], self.r_o[:, None])
            k, dk = k * self.w_o[:, None], dk * self.w_o[:, None]
            ddo = np.einsum("onk,nk->on", rel, V)
            G += np.einsum("on,onk->nk", k, rel)
            dG += np.einsum("on,onk->nk", 2.0 * dk * ddo, rel) + k.sum(axis=0)[:, None] * V
        return G, dG, float(closest), do2

    def gradient(self, q: np.ndarray) -> np.ndarray:
        """df_a/dq_r (rn); Psi_s is its negative."""
        P = q.reshape(-1, self.r)
        return self.evaluate(P, np.zeros_like(P))[0].ravel()

    def gradient_rate(self, q: np.ndarray, dq: np.ndarray) -> np.ndarray:
        """d/dt df_a/dq_r along dq_r (rn)."""
        return self.evaluate(q.reshape(-1, self.r), dq.reshape(-1, self.r))[1].ravel()


def distances(d2_min: float, do2: np.ndarray) -> tuple[np.ndarray, float]:
    """Smallest robot distance to each obstacle centre, and between two robots, from the squared
    distances of AutonomousTasks.evaluate."""
    nearest = np.sqrt(do2.min(axis=1)) if do2.size else np.zeros(0)
    return nearest, float(np.sqrt(d2_min))
