"""3-DOF Phantom Omni master arm: kinematics, dynamics and regressor, eqs. (1)-(2).

Assumptions (docs/model.md, section 1): the turret turns about y only (so
I1x, I1z and m1 drop out), q3 is the forearm's absolute angle (parallelogram
linkage), centres of mass at l1/2 and l2/2, gravity along -y. The home pose
q = 0 maps to X = 0.

The dynamics are linear in the 8-entry parameter vector ``theta`` (the paper's
Gamma_l = 0.01 I_8):

    M(q) dxi + C(q, dq) xi + g(q) = Y(q, dq, xi, dxi) theta.
"""
from __future__ import annotations

import math
from dataclasses import dataclass

import numpy as np

N_THETA = 8


@dataclass(frozen=True)
class OmniParameters:
    """Physical parameters in the paper's notation (Sec. V). Units are SI."""

    m1: float = 0.5
    m2: float = 0.3
    m3: float = 0.6
    l1: float = 25.0
    l2: float = 25.0
    I1x: float = 0.2
    I1y: float = 0.2
    I1z: float = 0.1
    I2x: float = 0.4
    I2y: float = 0.1
    I2z: float = 0.3
    I3x: float = 0.1
    I3y: float = 0.2
    I3z: float = 0.3
    g: float = 0.0


def theta_l(p: OmniParameters) -> np.ndarray:
    """Dynamic parameter vector Theta_l (8) from the physical parameters."""
    lc1, lc2 = p.l1 / 2.0, p.l2 / 2.0
    return np.array([
        p.I1y + p.I2z + p.I3y,
        p.I2y - p.I2z + p.m2 * lc1**2 + p.m3 * p.l1**2,
        p.I3z - p.I3y + p.m3 * lc2**2,
        p.m3 * p.l1 * lc2,
        p.I2x + p.m2 * lc1**2 + p.m3 * p.l1**2,
        p.I3x + p.m3 * lc2**2,
        p.g * (p.m2 * lc1 + p.m3 * p.l1),
        p.g * p.m3 * lc2,
    ])


def f_l(q: np.ndarray, l1: float, l2: float) -> np.ndarray:
    """Forward kinematics X_l = f_l(q_l), eq. (2)."""
    s1, c1 = np.sin(q[0]), np.cos(q[0])
    s2, c2 = np.sin(q[1]), np.cos(q[1])
    s3, c3 = np.sin(q[2]), np.cos(q[2])
    reach = l1 * c2 + l2 * s3
    return np.array([-s1 * reach, l2 - l2 * c3 + l1 * s2, -l1 + c1 * reach])


def J_l(q: np.ndarray, l1: float, l2: float) -> np.ndarray:
    """Jacobian J_l = df_l/dq_l, eq. (2)."""
    s1, c1 = np.sin(q[0]), np.cos(q[0])
    s2, c2 = np.sin(q[1]), np.cos(q[1])
    s3, c3 = np.sin(q[2]), np.cos(q[2])
    reach = l1 * c2 + l2 * s3
    return np.array([
        [-c1 * reach, l1 * s1 * s2, -l2 * s1 * c3],
        [0.0, l1 * c2, l2 * s3],
        [-s1 * reach, -l1 * c1 * s2, l2 * c1 * c3],
    ])


def dJ_l(q: np.ndarray, dq: np.ndarray, l1: float, l2: float) -> np.ndarray:
    """Time derivative of J_l along dq."""
    s1, c1 = np.sin(q[0]), np.cos(q[0])
    s2, c2 = np.sin(q[1]), np.cos(q[1])
    s3, c3 = np.sin(q[2]), np.cos(q[2])
    d1, d2, d3 = dq
    reach = l1 * c2 + l2 * s3
    dreach = -l1 * s2 * d2 + l2 * c3 * d3
    return np.array([
        [s1 * d1 * reach - c1 * dreach,
         l1 * (c1 * d1 * s2 + s1 * c2 * d2),
         -l2 * (c1 * d1 * c3 - s1 * s3 * d3)],
        [0.0, -l1 * s2 * d2, l2 * c3 * d3],
        [-c1 * d1 * reach - s1 * dreach,
         -l1 * (-s1 * d1 * s2 + c1 * c2 * d2),
         l2 * (-s1 * d1 * c3 - c1 * s3 * d3)],
    ])


def det_J_l(q: np.ndarray, l1: float, l2: float) -> float:
    """det J_l = -l1 l2 (l1 c2 + l2 s3) cos(q2 - q3); zero at the singular poses."""
    return -l1 * l2 * (l1 * np.cos(q[1]) + l2 * np.sin(q[2])) * np.cos(q[1] - q[2])


def M_l(q: np.ndarray, th: np.ndarray) -> np.ndarray:
    """Inertia matrix M_l(q_l), eq. (1)."""
    c2 = np.cos(q[1])
    s3 = np.sin(q[2])
    m23 = th[3] * np.sin(q[2] - q[1])
    m11 = th[0] + th[1] * c2**2 + th[2] * s3**2 + 2.0 * th[3] * c2 * s3
    return np.array([[m11, 0.0, 0.0], [0.0, th[4], m23], [0.0, m23, th[5]]])


def C_l(q: np.ndarray, dq: np.ndarray, th: np.ndarray) -> np.ndarray:
    """Coriolis/centrifugal matrix from Christoffel symbols (dM/dt - 2C is skew), eq. (1)."""
    s2, c2 = np.sin(q[1]), np.cos(q[1])
    s3, c3 = np.sin(q[2]), np.cos(q[2])
    a = th[1] * s2 * c2 + th[3] * s2 * s3
    b = th[2] * s3 * c3 + th[3] * c2 * c3
    k = th[3] * np.cos(q[2] - q[1])
    d1, d2, d3 = dq
    return np.array([
        [-a * d2 + b * d3, -a * d1, b * d1],
        [a * d1, 0.0, k * d3],
        [-b * d1, -k * d2, 0.0],
    ])


def g_l(q: np.ndarray, th: np.ndarray) -> np.ndarray:
    """Gravity torque g_l(q_l) = dG_l/dq_l, eq. (1)."""
    return np.array([0.0, th[6] * np.cos(q[1]), th[7] * np.sin(q[2])])


def Y_l(q: np.ndarray, dq: np.ndarray, xi: np.ndarray, dxi: np.ndarray) -> np.ndarray:
    """Regressor: Y_l(q, dq, xi, dxi) theta = M dxi + C(q, dq) xi + g (3 x 8)."""
    s2, c2 = np.sin(q[1]), np.cos(q[1])
    s3, c3 = np.sin(q[2]), np.cos(q[2])
    s32, c32 = np.sin(q[2] - q[1]), np.cos(q[2] - q[1])
    d1, d2, d3 = dq
    x1, x2, x3 = xi
    a1, a2, a3 = dxi
    Y = np.zeros((3, N_THETA))
    w12 = d2 * x1 + d1 * x2
    w13 = d3 * x1 + d1 * x3
    Y[0, 0] = a1
    Y[0, 1] = c2**2 * a1 - s2 * c2 * w12
    Y[0, 2] = s3**2 * a1 + s3 * c3 * w13
    Y[0, 3] = 2.0 * c2 * s3 * a1 - s2 * s3 * w12 + c2 * c3 * w13
    Y[1, 1] = s2 * c2 * d1 * x1
    Y[1, 3] = s32 * a3 + s2 * s3 * d1 * x1 + c32 * d3 * x3
    Y[1, 4] = a2
    Y[1, 6] = c2
    Y[2, 2] = -s3 * c3 * d1 * x1
    Y[2, 3] = s32 * a2 - c2 * c3 * d1 * x1 - c32 * d2 * x2
    Y[2, 5] = a3
    Y[2, 7] = s3
    return Y


def forward_dynamics(q: np.ndarray, dq: np.ndarray, tau: np.ndarray, th: np.ndarray) -> np.ndarray:
    """Joint acceleration from eq. (1): ddq = M^-1 (tau - C dq - g), tau = u_l + J_l^T F_l."""
    return np.linalg.solve(M_l(q, th), tau - C_l(q, dq, th) @ dq - g_l(q, th))


def state_derivative(x: np.ndarray, u: np.ndarray, F: np.ndarray, th: np.ndarray, l1: float, l2: float) -> np.ndarray:
    """d/dt [q_l, dq_l] from eq. (1) with tau = u_l + J_l^T F_l, in scalar arithmetic.

    The same dynamics as ``forward_dynamics`` (M_l is block diagonal: M12 = M13 = 0),
    written out because the master arm FMU calls it four times per RK4 sub-step.
    """
    q1, q2, q3, d1, d2, d3 = x.tolist()
    u1, u2, u3 = u.tolist()
    f1, f2, f3 = F.tolist()
    t0, t1, t2, t3, t4, t5, t6, t7 = th.tolist()
    s1, c1 = math.sin(q1), math.cos(q1)
    s2, c2 = math.sin(q2), math.cos(q2)
    s3, c3 = math.sin(q3), math.cos(q3)
    s32, c32 = math.sin(q3 - q2), math.cos(q3 - q2)
    reach = l1 * c2 + l2 * s3
    # tau = u + J^T F
    tau1 = u1 - reach * (c1 * f1 + s1 * f3)
    tau2 = u2 + l1 * (s1 * s2 * f1 + c2 * f2 - c1 * s2 * f3)
    tau3 = u3 + l2 * (-s1 * c3 * f1 + s3 * f2 + c1 * c3 * f3)
    a = t1 * s2 * c2 + t3 * s2 * s3
    b = t2 * s3 * c3 + t3 * c2 * c3
    k = t3 * c32
    # rhs = tau - C dq - g
    r1 = tau1 - (-2.0 * a * d1 * d2 + 2.0 * b * d1 * d3)
    r2 = tau2 - (a * d1 * d1 + k * d3 * d3) - t6 * c2
    r3 = tau3 - (-b * d1 * d1 - k * d2 * d2) - t7 * s3
    m11 = t0 + t1 * c2 * c2 + t2 * s3 * s3 + 2.0 * t3 * c2 * s3
    m23 = t3 * s32
    det = t4 * t5 - m23 * m23
    return np.array([d1, d2, d3, r1 / m11, (t5 * r2 - m23 * r3) / det, (t4 * r3 - m23 * r2) / det])
