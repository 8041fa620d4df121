"""Swarm of n fully actuated robots in R^r, eqs. (3)-(4).

Robot i obeys m_i ddq_ri + c_i dq_ri = u_ri + u_ei (M_ri = m_i I_r, C_ri = c_i I_r,
g_ri = 0; the paper uses m = 2, c = 1). Coordinates are stacked robot-major:
q_r = [q_r1^T, ..., q_rn^T]^T, so entry i*r + j is coordinate j of robot i.

The dynamics are linear in theta_r = [m per coordinate (rn), c per coordinate (rn)]:
M_r dxi + C_r xi = Y_r(xi, dxi) theta_r with Y_r = [diag(dxi), diag(xi)].
"""
from __future__ import annotations

import numpy as np
from scipy.linalg import expm


def default_grid(n: int, r: int) -> np.ndarray:
    """The paper scenario's start: robots at rest on rows of 4, 8 apart in x from 40, 10 apart in y from 14 (rn)."""
    return np.array([[40.0 + 8.0 * (i % 4), 14.0 + 10.0 * (i // 4)] + [0.0] * (r - 2) for i in range(n)]).ravel()


def coordinate_values(per_robot: np.ndarray, r: int) -> np.ndarray:
    """Repeat one value per robot for each of its r coordinates (length rn)."""
    return np.repeat(np.asarray(per_robot, dtype=float), r)


def theta_r(m: np.ndarray, c: np.ndarray, r: int) -> np.ndarray:
    """True parameter vector Theta_r (2rn) for per-robot masses m and dampings c."""
    return np.concatenate([coordinate_values(m, r), coordinate_values(c, r)])


def Y_r(xi: np.ndarray, dxi: np.ndarray) -> np.ndarray:
    """Regressor matrix Y_r(xi, dxi) = [diag(dxi), diag(xi)] (rn x 2rn)."""
    return np.hstack([np.diag(dxi), np.diag(xi)])


def Y_r_times(xi: np.ndarray, dxi: np.ndarray, th: np.ndarray) -> np.ndarray:
    """Y_r(xi, dxi) th without forming the matrix."""
    k = xi.size
    return dxi * th[:k] + xi * th[k:]


def Y_r_transpose_times(xi: np.ndarray, dxi: np.ndarray, s: np.ndarray) -> np.ndarray:
    """Y_r(xi, dxi)^T s without forming the matrix."""
    return np.concatenate([dxi * s, xi * s])


def acceleration(dq: np.ndarray, u: np.ndarray, m_coord: np.ndarray, c_coord: np.ndarray) -> np.ndarray:
    """ddq_r from eq. (4) with u = u_r + u_e."""
    return (u - c_coord * dq) / m_coord


def zoh_matrices(m: float, c: float, h: float) -> tuple[np.ndarray, np.ndarray]:
    """Exact discretization of m ddq + c dq = u for u held over h.

    Returns (Phi, Gam) with [q, dq](t + h) = Phi [q, dq](t) + Gam u: the state-space
    model (A, B) = ([[0, 1], [0, -c/m]], [[0], [1/m]]) sampled with a zero-order hold,
    from the matrix exponential of [[A, B], [0, 0]] h. This is what python-control's
    ``ss(A, B, C, D).sample(h, "zoh")`` computes, bit for bit (tests/test_swarm_model.py);
    importing python-control inside an FMU would add 0.85 s to every process's start.
    """
    aug = np.zeros((3, 3))
    aug[0, 1] = 1.0
    aug[1, 1] = -c / m
    aug[1, 2] = 1.0 / m
    E = expm(aug * h)
    return E[:2, :2], E[:2, 2]


def hold_matrices(m: float, c: float, h: float) -> np.ndarray:
    """Exact discretization of m ddq + c dq = u for u(t_k + s) = u + du s + d2u s^2/2 over h.

    Returns G (2 x 3): [q, dq](t + h) = Phi [q, dq](t) + G [u, du, d2u] (Phi as zoh_matrices), from the matrix
    exponential of the system augmented with the input's polynomial as states (u' = du, du' = d2u, d2u' = 0):
    the first column is zoh_matrices' Gam, the others are the first- and second-order holds' terms."""
    aug = np.zeros((5, 5))
    aug[0, 1] = 1.0
    aug[1, 1] = -c / m
    aug[1, 2] = 1.0 / m
    aug[2, 3] = aug[3, 4] = 1.0
    return expm(aug * h)[:2, 2:]


class ZohSwarm:
    """Exact zero-order-hold integrator of the swarm dynamics (4), cached per step size; with the input's rates,
    the exact integrator for an input polynomial over the step (``rate_step``)."""

    def __init__(self, m: np.ndarray, c: np.ndarray, r: int) -> None:
        self.m = np.asarray(m, dtype=float)
        self.c = np.asarray(c, dtype=float)
        self.r = r
        self._h: float | None = None

    def _discretize(self, h: float) -> None:
        distinct = {(mi, ci): zoh_matrices(mi, ci, h) for mi, ci in set(zip(self.m.tolist(), self.c.tolist()))}
        mats = [distinct[mi, ci] for mi, ci in zip(self.m.tolist(), self.c.tolist())]
        rep = self.r
        # Per-coordinate coefficients of the 2x2 maps, robot-major like q_r.
        self.p11 = np.repeat([P[0, 0] for P, _ in mats], rep)
        self.p12 = np.repeat([P[0, 1] for P, _ in mats], rep)
        self.p21 = np.repeat([P[1, 0] for P, _ in mats], rep)
        self.p22 = np.repeat([P[1, 1] for P, _ in mats], rep)
        self.g1 = np.repeat([G[0] for _, G in mats], rep)
        self.g2 = np.repeat([G[1] for _, G in mats], rep)
        holds = {key: hold_matrices(*key, h) for key in distinct}
        per_robot = np.array([holds[key] for key in zip(self.m.tolist(), self.c.tolist())])  # (n, 2, 3)
        # [du or d2u][q or dq][coordinate]: the terms of the input's rates, robot-major like q_r
        self.rate_terms = np.repeat(per_robot[:, :, 1:].transpose(2, 1, 0), rep, axis=2)
        self._h = h

    def coefficients(self, h: float) -> tuple[np.ndarray, ...]:
        """(p11, p12, p21, p22, g1, g2) per coordinate for the step h (discretized on a change of h)."""
        if self._h is None or abs(h - self._h) > 1e-15 * max(1.0, h):
            self._discretize(h)
        return self.p11, self.p12, self.p21, self.p22, self.g1, self.g2

    def rate_step(self, q: np.ndarray, dq: np.ndarray, du: np.ndarray, d2u: np.ndarray, h: float) -> None:
        """Add, in place, to a held step's (q_r, dq_r) the exact response to the input's rates du, d2u over h."""
        self.coefficients(h)
        (q1, d1), (q2, d2) = self.rate_terms
        q += q1 * du + q2 * d2u
        dq += d1 * du + d2 * d2u

    def step(self, q: np.ndarray, dq: np.ndarray, u: np.ndarray, h: float) -> tuple[np.ndarray, np.ndarray]:
        """Advance (q_r, dq_r) over h with u = u_r + u_e held constant."""
        self.coefficients(h)
        q_next = self.p11 * q + self.p12 * dq + self.g1 * u
        dq_next = self.p21 * q + self.p22 * dq + self.g2 * u
        return q_next, dq_next


def feedback_step(q: np.ndarray, dq: np.ndarray, u: np.ndarray, K: np.ndarray, m_coord: np.ndarray,
                  c_coord: np.ndarray, h: float, du: np.ndarray | None = None,
                  d2u: np.ndarray | None = None) -> tuple[np.ndarray, np.ndarray]:
    """(4) over h, exactly, for the input u(t_k + s) = u + du s + d2u s^2/2 + K (x(t_k + s) - x_k).

    x = [q_r, dq_r] (2 rn), K = du/dx (rn x 2 rn): a controller's law linearized at the step's start (the
    interface Jacobian, docs/master.md), so that the plant follows the loop's own feedback within the step
    instead of a held command. dx/dt = (A + B K) x + B (u + du s + d2u s^2/2 - K x_k) with A = [[0, I],
    [0, -diag(c/m)]], B = [0; diag(1/m)]; the matrix exponential of that system augmented with 1, s and
    s^2/2 as states. du, d2u None: held."""
    rn = q.size
    n = 2 * rn
    x = np.concatenate([q, dq])
    M = np.zeros((n + 3, n + 3))
    M[:rn, rn:n] = np.eye(rn)
    M[rn:n, :n] = K / m_coord[:, None]
    M[rn:n, rn:n] -= np.diag(c_coord / m_coord)
    M[rn:n, n] = (u - K @ x) / m_coord
    for column, rate in ((n + 1, du), (n + 2, d2u)):
        if rate is not None:
            M[rn:n, column] = rate / m_coord
    M[n + 1, n] = M[n + 2, n + 1] = 1.0  # s' = 1, (s^2/2)' = s
    E = expm(M * h)
    x = E[:n, :n] @ x + E[:n, n]
    return x[:rn], x[rn:]
