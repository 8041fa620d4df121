"""Task functions and autonomous tasks against finite differences and the paper's identities."""
import numpy as np
import pytest

from components.tasks import (
    AutonomousTasks,
    J_r,
    avoidance_coefficients,
    dJ_r,
    f_r,
    null_project,
    parse_tasks,
    pinv_apply,
)

RNG = np.random.default_rng(4)


def fd_jacobian(f, q, eps=1e-6):
    return np.column_stack([(f(q + eps * e) - f(q - eps * e)) / (2 * eps) for e in np.eye(q.size)])


@pytest.mark.parametrize("r,spec", [(2, "mean_x mean_y variance"), (3, "mean_1, mean_3, variance")])
def test_task_jacobian_matches_finite_differences(r, spec):
    tasks = parse_tasks(spec, r)
    q = RNG.normal(scale=10, size=6 * r)
    assert np.allclose(J_r(q, tasks, r), fd_jacobian(lambda x: f_r(x, tasks, r), q), atol=1e-6)
    dq = RNG.normal(size=q.size)
    fd = (J_r(q + 1e-6 * dq, tasks, r) - J_r(q - 1e-6 * dq, tasks, r)) / 2e-6
    assert np.allclose(dJ_r(dq, tasks, r), fd, atol=1e-8)


def test_task_values_are_centroid_and_variance():
    P = np.array([[0.0, 0.0], [2.0, 0.0], [2.0, 4.0], [0.0, 4.0]])
    X = f_r(P.ravel(), parse_tasks("mean_x mean_y variance", 2), 2)
    assert np.allclose(X, [1.0, 2.0, (4 * 1 + 4 * 4) / 8])  # (20), (22)


def test_pseudo_inverse_and_null_space():
    tasks = parse_tasks("mean_x mean_y variance", 2)
    q = RNG.normal(scale=10, size=16)
    J = J_r(q, tasks, 2)
    J_plus = np.column_stack([pinv_apply(J, e) for e in np.eye(3)])
    assert np.allclose(J @ J_plus, np.eye(3))
    psi = RNG.normal(size=16)
    assert np.allclose(J @ null_project(J, psi), 0.0, atol=1e-12)


def test_task_list_errors():
    with pytest.raises(ValueError, match="mean_z"):
        parse_tasks("mean_x mean_z", 2)
    with pytest.raises(ValueError, match="unknown task"):
        parse_tasks("centroid", 2)


def tasks_for(R_o=22.0, r_o=16.0):
    return AutonomousTasks(2, w_spread=1.0, centres=np.array([[110.0, 40.0], [75.0, -2.0]]),
                           R_o=np.array([R_o, 8.0]), r_o=np.array([r_o, 5.0]), w_o=np.array([228.0, 39.0]),
                           R_c=5.0, r_c=3.0, w_c=16.0)


def configurations():
    """Random swarms, plus robots inside each band and at the R and r boundaries."""
    base = np.array([[40, 14], [48, 14], [56, 14], [64, 14], [40, 24], [48, 24], [56, 24], [64, 24]], float)
    for _ in range(5):
        yield base + RNG.normal(scale=2.0, size=base.shape)
    inside = base.copy()
    inside[0] = [110 + 19.0, 40]     # in the big obstacle's band
    inside[1] = [75 + 6.0, -2]       # in a small obstacle's band
    inside[2] = inside[3] + [4.0, 0]  # two robots in the collision band
    yield inside


def test_autonomous_gradient_matches_finite_differences():
    a = tasks_for()
    for P in configurations():
        q = P.ravel()
        g = a.gradient(q)
        assert np.all(np.isfinite(g))
        assert np.allclose(g, fd_jacobian(lambda x: np.array([a.value(x)]), q, 1e-6)[0], rtol=1e-5, atol=1e-6)


def test_autonomous_rate_matches_finite_difference_of_gradient():
    a = tasks_for()
    for P in configurations():
        q, dq = P.ravel(), RNG.normal(size=P.size)
        fd = (a.gradient(q + 1e-6 * dq) - a.gradient(q - 1e-6 * dq)) / 2e-6
        assert np.allclose(a.gradient_rate(q, dq), fd, rtol=1e-5, atol=1e-6)


@pytest.mark.parametrize("d", [22.0, 16.0, 15.0, 16.0 + 1e-9, 21.999999, 0.0])
def test_avoidance_boundaries_are_finite(d):
    """At d = R the gradient is 0; for d <= r it is 0 by definition (the paper); never inf or NaN."""
    k, dk = avoidance_coefficients(np.array([d * d]), 22.0, 16.0)
    assert np.all(np.isfinite(k)) and np.all(np.isfinite(dk))
    if d >= 22.0 or d <= 16.0:
        assert k[0] == 0.0 and dk[0] == 0.0
    else:
        assert k[0] < 0.0  # pushes away from the obstacle: Psi_s = -k (q - q_o) points outwards


def test_obstacle_gradient_is_exact_gradient_times_weight():
    """Erratum 5: with weight R^2 - r^2 the gradient equals the paper's printed expression."""
    R, r, d = 22.0, 16.0, 19.0
    k, _ = avoidance_coefficients(np.array([d * d]), R, r)
    printed = 4 * (R**2 - r**2) ** 2 * (d**2 - R**2) / (d**2 - r**2) ** 3
    assert (R**2 - r**2) * k[0] == pytest.approx(printed)


def test_coincident_robots_give_finite_gradient():
    a = tasks_for()
    P = np.array([[40.0, 14.0], [40.0, 14.0], [56.0, 14.0]])
    assert np.all(np.isfinite(a.gradient(P.ravel())))
