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


def test_the_feedback_step_is_the_exact_response_of_the_loop_linearized_at_the_step_start():
    """swarm.feedback_step: m ddq + c dq = u + du s + d2u s^2/2 + K (x - x_k) over h, against an ODE solver;
    with K = 0 and the input held it is the zero-order hold's step."""
    from scipy.integrate import solve_ivp

    rng = np.random.default_rng(5)
    rn, h = 4, 0.04
    m, c = rng.uniform(1, 3, rn), rng.uniform(0.5, 2, rn)
    q, dq, u, du, d2u = (rng.normal(size=rn) for _ in range(5))
    K = rng.normal(scale=20.0, size=(rn, 2 * rn))
    x0 = np.concatenate([q, dq])

    def rhs(s: float, x: np.ndarray) -> np.ndarray:
        force = u + du * s + 0.5 * d2u * s * s + K @ (x - x0)
        return np.concatenate([x[rn:], (force - c * x[rn:]) / m])

    sol = solve_ivp(rhs, (0.0, h), x0, method="DOP853", rtol=1e-13, atol=1e-13)
    q1, dq1 = swarm.feedback_step(q, dq, u, K, m, c, h, du, d2u)
    assert np.allclose(np.concatenate([q1, dq1]), sol.y[:, -1], rtol=1e-10, atol=1e-12)
    q0, dq0 = swarm.feedback_step(q, dq, u, np.zeros((rn, 2 * rn)), m, c, h)
    for i in range(rn):
        P, G = swarm.zoh_matrices(m[i], c[i], h)
        assert np.allclose([q0[i], dq0[i]], P @ [q[i], dq[i]] + G * u[i], rtol=1e-12, atol=1e-14)
