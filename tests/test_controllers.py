"""The control laws: a_l and a_r are the derivatives of v_l and v_r; the closed loops obey (12)."""
import numpy as np
import pytest

from components import phantom_omni as omni
from components import swarm
from components.controllers import MasterLaw, SingularJacobianError, SwarmLaw
from components.tasks import AutonomousTasks, J_r, parse_tasks

L1 = L2 = 25.0
TH_L = omni.theta_l(omni.OmniParameters())


def master_law(alpha=10.0):
    return MasterLaw(alpha, 1.0, 1.0, 1.0, 1.0, np.full(8, 0.01), L1, L2)


def swarm_law(n=8):
    tasks = parse_tasks("mean_x mean_y variance", 2)
    auto = AutonomousTasks(2, 1.0, np.array([[110.0, 40.0]]), np.array([22.0]), np.array([16.0]),
                           np.array([228.0]), 5.0, 3.0, 16.0)
    return SwarmLaw(10.0, 1.0, 1.0, 1.0, 1.0, np.full(4 * n, 0.01), tasks, 2, auto)


def master_trajectory(t):
    q = np.array([-0.2 + 0.3 * np.sin(t), 0.1 + 0.2 * np.cos(0.7 * t), 0.2 + 0.1 * t])
    dq = np.array([0.3 * np.cos(t), -0.14 * np.sin(0.7 * t), 0.1])
    X_r = np.array([50 + 5 * t, 20 - t * t, 45 + np.sin(t)])
    dX_r = np.array([5.0, -2 * t, np.cos(t)])
    return q, dq, X_r, dX_r


def test_master_a_l_is_derivative_of_v_l():
    law = master_law()
    h, t = 1e-5, 0.4
    v = []
    for tt in (t - h, t + h):
        q, dq, X_r, dX_r = master_trajectory(tt)
        v.append(np.linalg.solve(omni.J_l(q, L1, L2), law.k_t * (X_r / law.alpha - omni.f_l(q, L1, L2))))
    q, dq, X_r, dX_r = master_trajectory(t)
    out = law.evaluate(q, dq, X_r, dX_r, np.zeros(8))
    J = omni.J_l(q, L1, L2)
    a = np.linalg.solve(J, law.k_t * out.de - omni.dJ_l(q, dq, L1, L2) @ (dq - out.s))
    assert np.allclose((v[1] - v[0]) / (2 * h), a, rtol=1e-6, atol=1e-8)
    assert np.allclose(out.p, -law.k_t * out.e + J @ dq)


def test_master_closed_loop_obeys_eq12():
    """With Theta_hat = Theta: M ds + C s + k_s s = -k_p J^T p + k_d J^T de + J^T F (12)."""
    law = master_law()
    rng = np.random.default_rng(5)
    q, dq, X_r, dX_r = master_trajectory(0.3)
    F = rng.normal(size=3)
    out = law.evaluate(q, dq, X_r, dX_r, TH_L)
    J = omni.J_l(q, L1, L2)
    ddq = omni.forward_dynamics(q, dq, out.u + J.T @ F, TH_L)
    v = dq - out.s
    a = np.linalg.solve(J, law.k_t * out.de - omni.dJ_l(q, dq, L1, L2) @ v)
    ds = ddq - a
    lhs = omni.M_l(q, TH_L) @ ds + omni.C_l(q, dq, TH_L) @ out.s + law.k_s * out.s
    rhs = -law.k_p * J.T @ out.p + law.k_d * J.T @ out.de + J.T @ F
    assert np.allclose(lhs, rhs, rtol=1e-9, atol=1e-7)
    Y = omni.Y_l(q, dq, v, a)
    assert np.allclose(out.dtheta, -0.01 * Y.T @ out.s)


def test_master_refuses_singular_jacobian():
    q = np.array([0.0, 0.0, -np.pi / 2 + 0.0])  # l1 c2 + l2 s3 = 0: tip on the q1 axis
    with pytest.raises(SingularJacobianError, match="singular"):
        master_law().evaluate(q, np.zeros(3), np.zeros(3), np.zeros(3), np.zeros(8))


def swarm_trajectory(t, n=8):
    i = np.arange(n)
    P = np.column_stack([88 + 6 * np.cos(i + 0.3 * t) + t, 30 + 5 * np.sin(i - 0.2 * t)])
    V = np.column_stack([-1.8 * np.sin(i + 0.3 * t) + 1, -1.0 * np.cos(i - 0.2 * t)])
    X_l = np.array([8 + 0.1 * t, 2.0, 4 + 0.2 * np.sin(t)])
    dX_l = np.array([0.1, 0.0, 0.2 * np.cos(t)])
    return P.ravel(), V.ravel(), X_l, dX_l


def accel_reference(law, q, dq, X_l, dX_l):
    """a_r, read off u: u is affine in Theta_hat and Y_r(v, a) [1..1, 0..0] = a."""
    unit_m = np.concatenate([np.ones(16), np.zeros(16)])
    return law.evaluate(q, dq, X_l, dX_l, unit_m).u - law.evaluate(q, dq, X_l, dX_l, np.zeros(32)).u


def test_swarm_a_r_is_derivative_of_v_r():
    """The analytic a_r against a central difference of v_r (8) along a trajectory, robots in the band."""
    law = swarm_law()
    h, t = 1e-5, 0.7
    q, _, _, _ = swarm_trajectory(t)
    assert np.any(np.linalg.norm(q.reshape(-1, 2) - [110, 40], axis=1) < 22)  # the obstacle task is active
    v = []
    for tt in (t - h, t + h):
        q, dq, X_l, dX_l = swarm_trajectory(tt)
        out = law.evaluate(q, dq, X_l, dX_l, np.zeros(32))
        v.append(law.v_r(q, out.e))
    q, dq, X_l, dX_l = swarm_trajectory(t)
    out = law.evaluate(q, dq, X_l, dX_l, np.zeros(32))
    assert np.allclose(dq - out.s, law.v_r(q, out.e), atol=1e-10)
    a = accel_reference(law, q, dq, X_l, dX_l)
    assert np.allclose((v[1] - v[0]) / (2 * h), a, rtol=1e-5, atol=1e-7)


def test_swarm_closed_loop_obeys_eq12():
    law = swarm_law()
    m, c = 2.0, 1.0
    th = swarm.theta_r(np.full(8, m), np.full(8, c), 2)
    q, dq, X_l, dX_l = swarm_trajectory(0.2)
    out = law.evaluate(q, dq, X_l, dX_l, th)
    ds = (out.u - c * dq) / m - accel_reference(law, q, dq, X_l, dX_l)  # ddq_r from (4), minus a_r
    J = J_r(q, law.tasks, 2)
    lhs = m * ds + c * out.s + law.k_s * out.s
    rhs = -law.k_p * J.T @ out.p + law.k_d * J.T @ out.de
    assert np.allclose(lhs, rhs, atol=1e-8)
    assert np.allclose(out.p, J @ out.s)
