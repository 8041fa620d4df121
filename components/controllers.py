"""The adaptive task-space controllers of Sec. III, eqs. (7), (8), (11), (13).

Both laws are algebraic in their inputs: at a time t they need the local joint
state and the received (delayed) task signal, and they return the control input,
the tracking error and the rate of the adaptive estimate (13). The estimate
Theta_hat is the only state; the FMUs and the monolithic reference integrate it.
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np

from components import phantom_omni as omni
from components import swarm
from components.tasks import AutonomousTasks, J_r, gram_inverse, null_project, pinv_apply, teleoperation


class SingularJacobianError(ArithmeticError):
    """The master arm's Jacobian is singular: the control law (7) is undefined there."""


@dataclass
class ControlOutput:
    """What a controller computes at one instant."""

    u: np.ndarray          # control input u_i, eq. (11)
    e: np.ndarray          # task-space tracking error e_i
    de: np.ndarray         # its derivative
    s: np.ndarray          # sliding variable s_i, eqs. (7)/(8)
    p: np.ndarray          # p_i = J_i s_i = -k_t e_i + dX_i
    X: np.ndarray          # local task-space position X_i
    dX: np.ndarray         # local task-space velocity dX_i
    dtheta: np.ndarray     # adaptive law (13): d/dt Theta_hat_i
    d2_min: float | None = None    # swarm: the smallest squared robot-robot distance
    do2: np.ndarray | None = None  # swarm: squared robot-obstacle distances (n_o x n)


@dataclass
class MasterLaw:
    """Master-side law. e_l = X_r(t - T_r)/alpha - X_l (erratum 1), eqs. (7), (11), (13)."""

    alpha: float
    k_t: float
    k_s: float
    k_p: float
    k_d: float
    Gamma: np.ndarray  # diagonal of Gamma_l (8)
    l1: float
    l2: float
    singular_tol: float = 1e-6

    def evaluate(self, q: np.ndarray, dq: np.ndarray, X_r_d: np.ndarray, dX_r_d: np.ndarray,
                 theta_hat: np.ndarray) -> ControlOutput:
        l1, l2 = self.l1, self.l2
        # |det J| relative to its largest value l1 l2 (l1 + l2): below tol the inverse is meaningless.
        if abs(omni.det_J_l(q, l1, l2)) < self.singular_tol * l1 * l2 * (l1 + l2):
            where = np.array2string(q, precision=4)
            raise SingularJacobianError(f"master arm Jacobian J_l is singular at q_l = {where}")
        J = omni.J_l(q, l1, l2)
        J_inv = np.linalg.inv(J)
        X = omni.f_l(q, l1, l2)
        dX = J @ dq
        e = X_r_d / self.alpha - X
        de = dX_r_d / self.alpha - dX
        v = J_inv @ (self.k_t * e)                                         # v_l = J^-1 k_t e_l
        a = J_inv @ (self.k_t * de - omni.dJ_l(q, dq, l1, l2) @ v)        # d/dt v_l (erratum 2)
        s = dq - v                                                         # (7)
        p = J @ s
        Y = omni.Y_l(q, dq, v, a)
        u = Y @ theta_hat - self.k_s * s + J.T @ (self.k_d * de - self.k_p * p)  # (11)
        dtheta = -self.Gamma * (Y.T @ s)                                   # (13)
        return ControlOutput(u, e, de, s, p, X, dX, dtheta)


@dataclass
class SwarmLaw:
    """Swarm-side law. e_r = alpha X_l(t - T_l) - X_r, eqs. (8), (11), (13).

    With Psi_s = -grad f_a, A = J_r J_r^T and z = A^-1 (k_t e_r - J_r Psi_s),

        v_r = J_r^+ k_t e_r + (I - J_r^+ J_r) Psi_s = J_r^T z + Psi_s            (erratum 3)
        a_r = d/dt v_r = dJ_r^T z + J_r^T A^-1 (k_t de_r - dJ_r Psi_s - J_r dPsi_s - dA z) + dPsi_s

    with dA = dJ_r J_r^T + J_r dJ_r^T and dPsi_s = -(Hessian of f_a) dq_r: the exact
    derivative of v_r along the motion (docs/model.md, section 4), no finite differences.
    """

    alpha: float
    k_t: float
    k_s: float
    k_p: float
    k_d: float
    Gamma: np.ndarray  # diagonal of Gamma_r (2rn)
    tasks: list[tuple[str, int]]
    r: int
    autonomous: AutonomousTasks

    def v_r(self, q: np.ndarray, e: np.ndarray) -> np.ndarray:
        """v_r(q_r, e_r) = J_r^+ k_t e_r + (I - J_r^+ J_r) Psi_s, straight from (8)."""
        J = J_r(q, self.tasks, self.r)
        return pinv_apply(J, self.k_t * e) + null_project(J, -self.autonomous.gradient(q))

    def evaluate(self, q: np.ndarray, dq: np.ndarray, X_l_d: np.ndarray, dX_l_d: np.ndarray,
                 theta_hat: np.ndarray) -> ControlOutput:
        r, k_t = self.r, self.k_t
        X, J, dJ = teleoperation(q, dq, self.tasks, r)
        dX = J @ dq
        e = self.alpha * X_l_d - X
        de = self.alpha * dX_l_d - dX
        G, dG, d2_min, do2 = self.autonomous.evaluate(q.reshape(-1, r), dq.reshape(-1, r))
        psi, dpsi = -G.ravel(), -dG.ravel()
        A_inv = gram_inverse(J @ J.T)
        z = A_inv @ (k_t * e - J @ psi)
        Jt_z, dJt_z = J.T @ z, dJ.T @ z
        v = Jt_z + psi
        a = dJt_z + J.T @ (A_inv @ (k_t * de - dJ @ psi - J @ dpsi - dJ @ Jt_z - J @ dJt_z)) + dpsi
        s = dq - v                                                         # (8)
        p = J @ s
        u = swarm.Y_r_times(v, a, theta_hat) - self.k_s * s + J.T @ (self.k_d * de - self.k_p * p)  # (11)
        dtheta = -self.Gamma * swarm.Y_r_transpose_times(v, a, s)          # (13)
        return ControlOutput(u, e, de, s, p, X, dX, dtheta, d2_min, do2)
