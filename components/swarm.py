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
    """Exact integrator of the swarm dynamics (4) for an input polynomial u + du s + d2u s^2/2 over the step
    (du = d2u = 0: the zero-order hold), cached per step size."""

    def __init__(self, m: np.ndarray, c: np.ndarray, r: int) -> None:
        self.m = np.asarray(m, dtype=float)
        self.c = np.asarray(c, dtype=float)
        self.r = r
        self._h: float | None = None

    def _discretize(self, h: float) -> None:
        pairs = list(zip(self.m.tolist(), self.c.tolist()))
        distinct = {key: (zoh_matrices(*key, h), hold_matrices(*key, h)) for key in set(pairs)}
        # per coordinate, robot-major like q_r: the 2x2 map, the held input's column and the rates' columns
        rows = [[P[0, 0], P[0, 1], P[1, 0], P[1, 1], G[0], G[1], H[0, 1], H[1, 1], H[0, 2], H[1, 2]]
                for (P, G), H in (distinct[key] for key in pairs)]
        self._terms = np.ascontiguousarray(np.repeat(np.array(rows).T, self.r, axis=1))
        self._h = h

    def terms(self, h: float) -> np.ndarray:
        """(10, rn): p11, p12, p21, p22, g1, g2 and the rates' q1, d1, q2, d2 per coordinate for the step h
        (discretized on a change of h): [q, dq](t + h) = [[p11, p12], [p21, p22]] [q, dq] + [g1, g2] u
        + [q1, d1] du + [q2, d2] d2u."""
        if self._h is None or abs(h - self._h) > 1e-15 * max(1.0, h):
            self._discretize(h)
        return self._terms

    def step(self, q: np.ndarray, dq: np.ndarray, u: np.ndarray, h: float, du: np.ndarray | float = 0.0,
             d2u: np.ndarray | float = 0.0) -> tuple[np.ndarray, np.ndarray]:
        """Advance (q_r, dq_r) over h for u = u_r + u_e moving at du, d2u (default: held constant)."""
        p11, p12, p21, p22, g1, g2, q1, d1, q2, d2 = self.terms(h)
        q_next = p11 * q + p12 * dq + g1 * u + (q1 * du + q2 * d2u)
        dq_next = p21 * q + p22 * dq + g2 * u + (d1 * du + d2 * d2u)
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
