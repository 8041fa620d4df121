"""Swarm dynamics: regressor identity and the exact zero-order-hold integration."""
import numpy as np

from components import swarm
from components.integrators import rk4_integrate, rk4_step


def test_rk4_step_known_answers():
    """One step of x' = x is the degree-4 Taylor polynomial of e^h; x' = f(t) is Simpson's rule, exact for cubics."""
    h = 0.3
    x = rk4_step(lambda t, x: x, 0.0, np.array([2.0]), h)
    assert abs(x[0] - 2.0 * (1 + h + h**2 / 2 + h**3 / 6 + h**4 / 24)) < 1e-15
    x = rk4_step(lambda t, x: np.array([4 * t**3 - 3 * t**2 + 1.0]), 1.0, np.array([0.5]), h)
    exact = 0.5 + ((1 + h) ** 4 - 1) - ((1 + h) ** 3 - 1) + h  # the integral of 4t^3 - 3t^2 + 1 over [1, 1 + h]
    assert abs(x[0] - exact) < 1e-14


def test_regressor_equals_dynamics():
    rng = np.random.default_rng(2)
    n, r = 5, 3
    m, c = rng.uniform(1, 3, n), rng.uniform(0.5, 2, n)
    th = swarm.theta_r(m, c, r)
    xi, dxi = rng.normal(size=n * r), rng.normal(size=n * r)
    expected = np.repeat(m, r) * dxi + np.repeat(c, r) * xi
    assert np.allclose(swarm.Y_r(xi, dxi) @ th, expected)
    assert np.allclose(swarm.Y_r_times(xi, dxi, th), expected)
    s = rng.normal(size=n * r)
    assert np.allclose(swarm.Y_r_transpose_times(xi, dxi, s), swarm.Y_r(xi, dxi).T @ s)


def test_zero_order_hold_matches_fine_rk4():
    rng = np.random.default_rng(3)
    n, r, h = 4, 2, 0.05
    m, c = np.array([2.0, 1.0, 3.0, 0.5]), np.array([1.0, 0.0, 2.0, 0.1])
    q, dq, u = rng.normal(size=n * r), rng.normal(size=n * r), rng.normal(size=n * r)
    mc, cc = np.repeat(m, r), np.repeat(c, r)

    def rhs(t, x):
        return np.concatenate([x[n * r:], swarm.acceleration(x[n * r:], u, mc, cc)])

    ref = rk4_integrate(rhs, 0.0, np.concatenate([q, dq]), h, 1e-4)
    q1, dq1 = swarm.ZohSwarm(m, c, r).step(q, dq, u, h)
    assert np.allclose(q1, ref[: n * r], atol=1e-12)
    assert np.allclose(dq1, ref[n * r:], atol=1e-12)


def test_the_plant_discretization_is_python_controls_zero_order_hold_bit_for_bit():
    import control

    for m, c, h in [(2.0, 1.0, 0.005), (2.0, 1.0, 0.001), (3.5, 0.2, 0.01), (0.7, 4.0, 0.05)]:
        Phi, Gam = swarm.zoh_matrices(m, c, h)
        sampled = control.ss([[0.0, 1.0], [0.0, -c / m]], [[0.0], [1.0 / m]], np.eye(2), np.zeros((2, 1))).sample(
            h, method="zoh")
        assert np.array_equal(Phi, sampled.A) and np.array_equal(Gam, np.asarray(sampled.B)[:, 0])
