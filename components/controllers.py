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
from components.tasks import AutonomousTasks, J_r, f_r, null_project, pinv_apply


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
        J = omni.J_l(q, self.l1, self.l2)
        # |det J| relative to its largest value l1 l2 (l1 + l2): below tol the inverse is meaningless.
        if abs(omni.det_J_l(q, self.l1, self.l2)) < self.singular_tol * self.l1 * self.l2 * (self.l1 + self.l2):
            raise SingularJacobianError(f"master arm Jacobian J_l is singular at q_l = {np.array2string(q, precision=4)}")
        X = omni.f_l(q, self.l1, self.l2)
        dX = J @ dq
        e = X_r_d / self.alpha - X
        de = dX_r_d / self.alpha - dX
        v = np.linalg.solve(J, self.k_t * e)                        # v_l = J^-1 k_t e_l
        a = np.linalg.solve(J, self.k_t * de - omni.dJ_l(q, dq, self.l1, self.l2) @ v)  # erratum 2
        s = dq - v                                                  # (7)
        p = J @ s
        Y = omni.Y_l(q, dq, v, a)
        u = Y @ theta_hat - self.k_s * s - self.k_p * (J.T @ p) + self.k_d * (J.T @ de)  # (11)
        dtheta = -self.Gamma * (Y.T @ s)                            # (13)
        return ControlOutput(u, e, de, s, p, X, dX, dtheta)


@dataclass
class SwarmLaw:
    """Swarm-side law. e_r = alpha X_l(t - T_l) - X_r, eqs. (8), (11), (13).

    a_r = d/dt v_r is a central directional difference along dq_r of
    v_r(q) = J_r^+ k_t e_r + (I - J_r^+ J_r) Psi_s(q) (model_equations.md
    section 4) plus the exact J_r^+ k_t de_r; its error is O(delta^2).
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
    fd_delta: float = 1e-6

    def v_r(self, q: np.ndarray, e: np.ndarray) -> np.ndarray:
        """v_r = J_r^+ k_t e_r + (I - J_r^+ J_r) Psi_s (erratum 3)."""
        J = J_r(q, self.tasks, self.r)
        return pinv_apply(J, self.k_t * e) + null_project(J, -self.autonomous.gradient(q))

    def evaluate(self, q: np.ndarray, dq: np.ndarray, X_l_d: np.ndarray, dX_l_d: np.ndarray,
                 theta_hat: np.ndarray) -> ControlOutput:
        J = J_r(q, self.tasks, self.r)
        X = f_r(q, self.tasks, self.r)
        dX = J @ dq
        e = self.alpha * X_l_d - X
        de = self.alpha * dX_l_d - dX
        v = pinv_apply(J, self.k_t * e) + null_project(J, -self.autonomous.gradient(q))
        a = pinv_apply(J, self.k_t * de)
        speed = np.max(np.abs(dq))
        if speed > 0.0:
            eps = self.fd_delta * (1.0 + np.max(np.abs(q))) / speed
            a = a + (self.v_r(q + eps * dq, e) - self.v_r(q - eps * dq, e)) / (2.0 * eps)
        s = dq - v                                                  # (8)
        p = J @ s
        u = (swarm.Y_r_times(v, a, theta_hat) - self.k_s * s
             - self.k_p * (J.T @ p) + self.k_d * (J.T @ de))        # (11)
        dtheta = -self.Gamma * swarm.Y_r_transpose_times(v, a, s)   # (13)
        return ControlOutput(u, e, de, s, p, X, dX, dtheta)
