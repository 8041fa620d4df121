"""Phantom Omni model: kinematics against finite differences, dynamics identities, energy."""
import numpy as np
import pytest

from components import phantom_omni as omni
from components.integrators import rk4_integrate

RNG = np.random.default_rng(1)
L1, L2 = 25.0, 25.0
PAPER = omni.OmniParameters()
GRAVITY = omni.OmniParameters(g=9.81)


def random_states(k: int = 20):
    for _ in range(k):
        yield RNG.uniform(-1.2, 1.2, 3), RNG.normal(size=3), RNG.normal(size=3), RNG.normal(size=3)


def test_home_pose_maps_to_origin():
    assert np.allclose(omni.f_l(np.zeros(3), L1, L2), 0.0, atol=1e-12)


def test_theta_of_the_paper_parameters():
    assert np.allclose(omni.theta_l(PAPER), [0.7, 421.675, 93.85, 187.5, 422.275, 93.85, 0.0, 0.0])


def test_jacobian_matches_finite_differences():
    eps = 1e-6
    for q, *_ in random_states():
        fd = np.column_stack([(omni.f_l(q + eps * e, L1, L2) - omni.f_l(q - eps * e, L1, L2)) / (2 * eps)
                              for e in np.eye(3)])
        assert np.allclose(omni.J_l(q, L1, L2), fd, atol=1e-6)
        assert omni.det_J_l(q, L1, L2) == pytest.approx(np.linalg.det(omni.J_l(q, L1, L2)), rel=1e-9, abs=1e-9)


def test_jacobian_rate_matches_finite_differences():
    eps = 1e-6
    for q, dq, *_ in random_states():
        fd = (omni.J_l(q + eps * dq, L1, L2) - omni.J_l(q - eps * dq, L1, L2)) / (2 * eps)
        assert np.allclose(omni.dJ_l(q, dq, L1, L2), fd, atol=1e-6)


@pytest.mark.parametrize("params", [PAPER, GRAVITY])
def test_regressor_equals_dynamics(params):
    th = omni.theta_l(params)
    for q, dq, xi, dxi in random_states():
        lhs = omni.Y_l(q, dq, xi, dxi) @ th
        rhs = omni.M_l(q, th) @ dxi + omni.C_l(q, dq, th) @ xi + omni.g_l(q, th)
        assert np.allclose(lhs, rhs, rtol=1e-12, atol=1e-9)


def test_inertia_rate_minus_twice_coriolis_is_skew():
    th = omni.theta_l(PAPER)
    eps = 1e-6
    for q, dq, *_ in random_states():
        dM = (omni.M_l(q + eps * dq, th) - omni.M_l(q - eps * dq, th)) / (2 * eps)
        N = dM - 2 * omni.C_l(q, dq, th)
        assert np.allclose(N, -N.T, atol=1e-5)
        assert np.all(np.linalg.eigvalsh(omni.M_l(q, th)) > 0)


def test_scalar_state_derivative_matches_matrix_form():
    th = omni.theta_l(GRAVITY)
    for q, dq, u, F in random_states():
        x = np.concatenate([q, dq])
        tau = u + omni.J_l(q, L1, L2).T @ F
        expected = np.concatenate([dq, omni.forward_dynamics(q, dq, tau, th)])
        assert np.allclose(omni.state_derivative(x, u, F, th, L1, L2), expected, rtol=1e-12, atol=1e-12)


def test_free_motion_conserves_energy():
    """With u = F = 0 the total energy 1/2 dq^T M dq + G(q) is constant (G = th7 s2 - th8 c3)."""
    th = omni.theta_l(GRAVITY)

    def energy(x):
        q, dq = x[:3], x[3:]
        return 0.5 * dq @ omni.M_l(q, th) @ dq + th[6] * np.sin(q[1]) - th[7] * np.cos(q[2])

    x0 = np.array([0.3, -0.2, 0.4, 0.5, -0.3, 0.2])
    zero = np.zeros(3)
    x = rk4_integrate(lambda t, x: omni.state_derivative(x, zero, zero, th, L1, L2), 0.0, x0, 2.0, 1e-3)
    assert energy(x) == pytest.approx(energy(x0), rel=1e-8)
    assert not np.allclose(x, x0)
