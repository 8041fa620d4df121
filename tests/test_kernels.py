"""The compiled kernels (numba) against the numpy reference of the model library, and both paths through the FMUs.

Tolerance: 1e-11 relative to each output's scale. The kernels evaluate the same
equations in another order (sums accumulated in loops, the 3 x 3 inverses by the
adjugate instead of LAPACK), so they agree to rounding amplified by the condition
of J_r J_r^T and J_l (below 1e4 at these states): about 1e-13, with a margin.
"""
import json
import math
import os
import subprocess
import sys

import numpy as np
import pytest

from components import phantom_omni as omni
from components import swarm
from components.compiled import KERNELS, load
from components.controllers import MasterLaw, SwarmLaw
from components.integrators import rk4_integrate
from components.tasks import RANK_TOL, AutonomousTasks, J_r, distances, parse_tasks
from helpers import PAPER

pytestmark = pytest.mark.skipif(KERNELS is None, reason="numba is not installed")
RTOL = 1e-11


def close(a, b):
    scale = max(1.0, float(np.max(np.abs(b))))
    assert np.max(np.abs(np.asarray(a) - np.asarray(b))) <= RTOL * scale, (a, b)


def swarm_states():
    """(law, q, dq, X_l_d, dX_l_d, theta_hat) with the collision and obstacle terms active, in 2-D and 3-D."""
    rng = np.random.default_rng(11)
    out = []
    for r, n in ((2, 8), (3, 6), (2, 16)):
        tasks = parse_tasks("mean_x mean_y variance" if r == 2 else "mean_1 mean_3 variance", r)
        centres = np.array([[110.0, 40.0, 0.0], [75.0, -2.0, 1.0]])[:, :r]
        auto = AutonomousTasks(r, 1.0, centres, np.array([22.0, 8.0]), np.array([16.0, 5.0]),
                               np.array([228.0, 39.0]), 5.0, 3.0, 16.0)
        law = SwarmLaw(10.0, 1.3, 0.9, 1.1, 0.7, rng.uniform(0.005, 0.02, 2 * r * n), tasks, r, auto)
        for _ in range(4):
            P = rng.uniform(-30.0, 30.0, (n, r)) + centres[0]
            P[0] = centres[0] + 19.0 * np.eye(r)[0]  # inside obstacle 1's band 16 < d < 22
            P[1] = P[0] + 4.0 * np.eye(r)[-1]         # a pair inside the collision band 3 < d < 5
            P[2] = centres[1] + 6.5 * np.eye(r)[0]    # inside obstacle 2's band
            q, dq = P.ravel(), rng.normal(size=n * r)
            out.append((law, q, dq, rng.normal(size=3) * 5, rng.normal(size=3), rng.normal(size=2 * r * n)))
    return out


def constants(law):
    auto = law.autonomous
    return KERNELS.pack_swarm_constants(alpha=law.alpha, k_t=law.k_t, k_s=law.k_s, k_p=law.k_p, k_d=law.k_d,
                                        w_spread=auto.w_spread, R_c=auto.R_c, r_c=auto.r_c, w_c=auto.w_c,
                                        rank_tol=RANK_TOL)


def test_the_swarm_constants_are_packed_by_name():
    packed = KERNELS.pack_swarm_constants(**{k: float(i) for i, k in enumerate(reversed(KERNELS.SWARM_CONSTANTS))})
    assert packed[KERNELS.ALPHA] == len(KERNELS.SWARM_CONSTANTS) - 1 and packed[KERNELS.RANK] == 0.0
    with pytest.raises(KeyError, match="exactly"):
        KERNELS.pack_swarm_constants(alpha=1.0)


def test_the_swarm_law_kernel_defers_other_than_three_tasks():
    law, q, dq, X_l_d, dX_l_d, th = swarm_states()[0]
    auto, rn = law.autonomous, q.size
    args = [np.empty(k) for k in (rn, 2, 2, 2, rn, 2, 2 * rn, len(auto.R_o))]
    two = np.array([0, 1], dtype=np.int64)
    assert KERNELS.swarm_law(q, dq, X_l_d[:2], dX_l_d[:2], th, law.Gamma, two, law.r, constants(law), auto.centres,
                             auto.R_o, auto.r_o, auto.w_o, *args, th, 0.0) == -1.0


@pytest.mark.parametrize("k", range(12))
def test_swarm_law_kernel_equals_the_numpy_law(k):
    law, q, dq, X_l_d, dX_l_d, th = swarm_states()[k]
    ref = law.evaluate(q, dq, X_l_d, dX_l_d, th)
    auto = law.autonomous
    assert np.any((ref.do2 > auto.r_o[:, None] ** 2) & (ref.do2 < auto.R_o[:, None] ** 2))  # obstacle term active
    P = q.reshape(-1, law.r)
    d2 = np.sum((P[:, None] - P[None]) ** 2, axis=2)[np.triu_indices(len(P), 1)]
    assert np.any((d2 > 9.0) & (d2 < 25.0))  # collision term active
    rn, m = q.size, 3
    u, s, dtheta = np.empty(rn), np.empty(rn), np.empty(2 * rn)
    X, dX, e, p, d_obstacle = np.empty(m), np.empty(m), np.empty(m), np.empty(m), np.empty(len(auto.R_o))
    codes = np.array([j if kind == "mean" else -1 for kind, j in law.tasks], dtype=np.int64)
    d_robot = KERNELS.swarm_law(q, dq, X_l_d, dX_l_d, th, law.Gamma, codes, law.r, constants(law), auto.centres,
                                auto.R_o, auto.r_o, auto.w_o, u, X, dX, e, s, p, dtheta, d_obstacle, th, 0.0)
    for got, want in ((u, ref.u), (X, ref.X), (dX, ref.dX), (e, ref.e), (s, ref.s), (p, ref.p),
                      (dtheta, ref.dtheta)):
        close(got, want)
    want_obstacle, want_robot = distances(ref.d2_min, ref.do2)
    close(d_obstacle, want_obstacle)
    assert math.isclose(d_robot, want_robot, rel_tol=RTOL)
    # the trapezoid's second half: the estimate th_base + half dtheta (dtheta does not depend on it), and u there
    th_end = np.empty(2 * rn)
    KERNELS.swarm_law(q, dq, X_l_d, dX_l_d, th_end, law.Gamma, codes, law.r, constants(law), auto.centres, auto.R_o,
                      auto.r_o, auto.w_o, u, X, dX, e, s, p, dtheta, d_obstacle, th, 0.0025)
    at_end = law.evaluate(q, dq, X_l_d, dX_l_d, th + 0.0025 * ref.dtheta)
    close(th_end, th + 0.0025 * ref.dtheta)
    close(u, at_end.u)


@pytest.mark.parametrize("k", [0, 4, 8])
def test_the_interface_jacobian_kernel_is_the_forward_difference_of_the_numpy_law(k):
    """swarm_law_jacobian's K = du/d(q, dq) against forward differences of SwarmLaw.evaluate with the same steps,
    to the rounding of a difference of nearby laws (1e-11 of u's scale over the step, 1.5e-8 |x|)."""
    law, q, dq, X_l_d, dX_l_d, th = swarm_states()[k]
    auto, rn = law.autonomous, q.size
    codes = np.array([j if kind == "mean" else -1 for kind, j in law.tasks], dtype=np.int64)
    u = law.evaluate(q, dq, X_l_d, dX_l_d, th).u
    K = np.empty((rn, 2 * rn))
    assert KERNELS.swarm_law_jacobian(q, dq, X_l_d, dX_l_d, th, law.Gamma, codes, law.r, constants(law),
                                      auto.centres, auto.R_o, auto.r_o, auto.w_o, u, K) == 0.0
    x = np.concatenate([q, dq])
    for j in range(2 * rn):
        moved = x.copy()
        moved[j] += (step := 1.5e-8 * max(1.0, abs(x[j])))
        want = (law.evaluate(moved[:rn], moved[rn:], X_l_d, dX_l_d, th).u - u) / step
        assert np.max(np.abs(K[:, j] - want)) <= 1e-11 * max(1.0, np.max(np.abs(u))) / step, j


def test_swarm_law_kernel_defers_a_rank_deficient_J_r_to_the_pseudo_inverse_law():
    """Coincident robots (FMPy's simulate_ssp starts every connector at 0): the kernel returns -1 and the numpy
    law, with the pseudo-inverse of J_r J_r^T, gives the minimum-norm solution (u_r = 0 at rest, no estimate)."""
    law, _, _, X_l_d, dX_l_d, th = swarm_states()[0]
    auto, rn = law.autonomous, 16
    q = np.zeros(rn)
    args = [np.empty(k) for k in (rn, 3, 3, 3, rn, 3, 2 * rn, len(auto.R_o))]
    codes = np.array([j if kind == "mean" else -1 for kind, j in law.tasks], dtype=np.int64)
    assert KERNELS.swarm_law(q, q, X_l_d, dX_l_d, th, law.Gamma, codes, law.r, constants(law), auto.centres,
                             auto.R_o, auto.r_o, auto.w_o, *args, th, 0.0) == -1.0
    out = law.evaluate(q, q, X_l_d, dX_l_d, th)
    J = J_r(q, law.tasks, law.r)
    assert np.linalg.matrix_rank(J) == 2 and np.all(np.isfinite(out.u))
    reachable = [kind == "mean" for kind, _ in law.tasks]  # J J^+ k_t e: the rows J can still move
    assert np.allclose(J @ (q - out.s), law.k_t * out.e * reachable)
    assert np.allclose(out.s, -np.linalg.pinv(J) @ (law.k_t * out.e))  # J^+ = J^T (J J^T)^+ = pinv(J)


@pytest.mark.parametrize("seed", range(6))
def test_master_law_kernel_equals_the_numpy_law(seed):
    rng = np.random.default_rng(seed)
    law = MasterLaw(10.0, 1.2, 0.8, 1.1, 0.9, rng.uniform(0.005, 0.02, 8), 25.0, 24.0)
    q = np.array([-0.2, 0.1, 0.2]) + rng.normal(scale=0.3, size=3)
    dq, X_r, dX_r, th = rng.normal(size=3), rng.normal(size=3) * 50, rng.normal(size=3), rng.normal(size=8) * 100
    ref = law.evaluate(q, dq, X_r, dX_r, th)
    u, e, s, p, dtheta = np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(8)
    det = KERNELS.master_law(q, dq, X_r, dX_r, th, law.alpha, law.k_t, law.k_s, law.k_p, law.k_d, law.Gamma, law.l1,
                             law.l2, u, e, s, p, dtheta, th, 0.0)
    assert math.isclose(det, omni.det_J_l(q, law.l1, law.l2), rel_tol=1e-14)
    for got, want in ((u, ref.u), (e, ref.e), (s, ref.s), (p, ref.p), (dtheta, ref.dtheta)):
        close(got, want)
    th_end = np.empty(8)  # the trapezoid's second half, as in the swarm law's test
    KERNELS.master_law(q, dq, X_r, dX_r, th_end, law.alpha, law.k_t, law.k_s, law.k_p, law.k_d, law.Gamma, law.l1,
                       law.l2, u, e, s, p, dtheta, th, 0.0025)
    close(th_end, th + 0.0025 * ref.dtheta)
    close(u, law.evaluate(q, dq, X_r, dX_r, th + 0.0025 * ref.dtheta).u)


def test_arm_and_swarm_step_kernels_equal_the_numpy_models():
    rng = np.random.default_rng(3)
    th = omni.theta_l(omni.OmniParameters(g=9.81))
    x, u, F = np.array([-0.2, 0.1, 0.2, 0.3, -0.1, 0.2]), rng.normal(size=3), rng.normal(size=3)
    want = rk4_integrate(lambda t, y: omni.state_derivative(y, u, F, th, 25.0, 25.0), 0.0, x, 0.005, 0.001)
    got = x.copy()
    zero = np.zeros(3)
    KERNELS.arm_rk4(got, u, zero, zero, F, zero, zero, th, 25.0, 25.0, 0.005, 5)
    close(got, want)
    q, dq, X, dX = np.empty(3), np.empty(3), np.empty(3), np.empty(3)
    KERNELS.arm_outputs(want, 25.0, 25.0, q, dq, X, dX)
    close(X, omni.f_l(want[:3], 25.0, 25.0))
    close(dX, omni.J_l(want[:3], 25.0, 25.0) @ want[3:])
    zoh = swarm.ZohSwarm(np.array([2.0, 3.0]), np.array([1.0, 0.5]), 2)
    q0, dq0, u_r, u_e = rng.normal(size=4), rng.normal(size=4), rng.normal(size=4), rng.normal(size=4)
    du_r, du_e, d2u_r, d2u_e = (rng.normal(size=4) for _ in range(4))
    for rates in ((np.zeros(4),) * 4, (du_r, du_e, d2u_r, d2u_e)):  # held, and moving
        want_q, want_dq = zoh.step(q0, dq0, u_r + u_e, 0.01, rates[0] + rates[1], rates[2] + rates[3])
        q1, dq1 = q0.copy(), dq0.copy()
        KERNELS.zoh_step(q1, dq1, u_r, u_e, *rates, zoh.terms(0.01))
        close(q1, want_q)
        close(dq1, want_dq)
    theta, dtheta = rng.normal(size=32), rng.normal(size=32)
    updated = theta.copy()
    KERNELS.add_scaled(updated, 0.005, dtheta)
    assert np.array_equal(updated, theta + 0.005 * dtheta)  # (13): the same two roundings as numpy's


def test_the_kernel_cache_lives_outside_the_fmu(tmp_path, monkeypatch):
    """The kernels load from a stable copy named by their hash, so numba's cache survives fresh FMU folders."""
    monkeypatch.setenv("HSI_COSIM_KERNEL_CACHE", str(tmp_path))
    monkeypatch.delitem(sys.modules, KERNELS.__name__)
    module = load()
    assert module.__file__.startswith(str(tmp_path)) and os.stat(module.__file__).st_mtime == 1_000_000_000
    monkeypatch.setenv("HSI_COSIM_KERNELS", "numpy")
    assert load() is None


def test_compiled_and_numpy_fmus_give_the_same_run(tmp_path, fmu_dir):
    """The same 10 s of the paper run through the FMUs on both paths (a fresh process each)."""
    def run(kernels: str) -> dict:
        out = tmp_path / kernels
        env = dict(os.environ, HSI_COSIM_KERNELS=kernels)
        done = subprocess.run([sys.executable, "-m", "hsi_cosim.cli", "--fmu-dir", str(fmu_dir), "run",
                               str(PAPER), "--stop-time", "10", "--out", str(out), "--quiet",
                               "--no-plots"], env=env, capture_output=True, text=True, timeout=300)
        assert done.returncode == 0, done.stderr
        lines = (out / "results.csv").read_text().splitlines()
        head = json.loads("[" + lines[0] + "]")
        return dict(zip(head, np.loadtxt(lines[1:], delimiter=",").T))

    a, b = run("numba"), run("numpy")
    for name in a:
        if name.startswith(("master_arm.X_l", "swarm_ctrl.X_r")):
            assert np.max(np.abs(a[name] - b[name])) <= 1e-9 * np.ptp(b[name]), name


@pytest.mark.parametrize("w_spread,w_c", [(1.0, 16.0), (0.0, 16.0), (1.0, 0.0), (0.0, 0.0)])
@pytest.mark.parametrize("r,n,extent,together", [(2, 300, 3000.0, False), (3, 120, 200.0, False),
                                                  (2, 64, 20.0, False), (2, 40, 50.0, True)],
                         ids=["2-D sparse: the grid coarsened", "3-D", "2-D dense: every robot in a band",
                              "2-D with two robots at one point"])
def test_the_cell_list_and_the_pair_loop_equal_the_all_pairs_numpy_law(w_spread, w_c, r, n, extent, together):
    """Collision avoidance through the cell list, the spread term once per pair, and the closest pair found
    with either task off, against the numpy law's all-pairs sums."""
    rng = np.random.default_rng(n)
    tasks = parse_tasks("mean_x mean_y variance" if r == 2 else "mean_1 mean_3 variance", r)
    auto = AutonomousTasks(r, w_spread, np.zeros((1, r)), np.array([22.0]), np.array([16.0]), np.array([228.0]),
                           5.0, 3.0, w_c)
    law = SwarmLaw(10.0, 1.3, 0.9, 1.1, 0.7, rng.uniform(0.005, 0.02, 2 * r * n), tasks, r, auto)
    P = rng.uniform(-extent, extent, (n, r))
    P[1] = P[0] + 4.0 * np.eye(r)[0]  # a pair inside the collision band
    P[3] = P[2] + 40.0 * np.eye(r)[-1]  # the closest pair of a sparse swarm may lie beyond R_c
    if together:
        P[5] = P[4]  # 1/d infinite: the planar loop hands the spread term to the general one
    q, dq = P.ravel(), rng.normal(size=n * r)
    X_l_d, dX_l_d, th = rng.normal(size=3) * 5, rng.normal(size=3), rng.normal(size=2 * r * n)
    ref = law.evaluate(q, dq, X_l_d, dX_l_d, th)
    rn = q.size
    u, s, dtheta = np.empty(rn), np.empty(rn), np.empty(2 * rn)
    X, dX, e, p, d_obstacle = np.empty(3), np.empty(3), np.empty(3), np.empty(3), np.empty(1)
    codes = np.array([j if kind == "mean" else -1 for kind, j in law.tasks], dtype=np.int64)
    d_robot = KERNELS.swarm_law(q, dq, X_l_d, dX_l_d, th, law.Gamma, codes, r, constants(law), auto.centres,
                                auto.R_o, auto.r_o, auto.w_o, u, X, dX, e, s, p, dtheta, d_obstacle, th, 0.0)
    for got, want in ((u, ref.u), (s, ref.s), (dtheta, ref.dtheta)):
        close(got, want)
    assert math.isclose(d_robot, distances(ref.d2_min, ref.do2)[1], rel_tol=RTOL)
