"""The swarm loop's interface Jacobian (docs/master.md, "Interface Jacobian"): the controller's K_r against
differences of its own u_r, the plant's step against an ODE solver, both in a C host, and the paper loop at twice
the hold's largest bounded step."""
import numpy as np
import pytest
from native_hosts import CLEAN, Case, rows, run_host

from fmu_build import build_fmu
from helpers import PAPER, SCENARIOS
from hsi_cosim import scenario
from hsi_cosim.studies.run import simulate

JACOBIAN = {"robots": 8, "dims": 2, "jacobian": 1}


def test_the_swarm_controller_gives_du_r_dx_as_differences_of_its_own_u_r(slave, fmu_dir):
    """K_r (forward differences inside the FMU) against central differences of the u_r the FMU gives for moved
    q_r, dq_r, through FMPy; a robot pair inside the collision band R_c and one robot inside an obstacle's R_o, so
    that every term of (11) and (24) moves."""
    ctrl = slave(build_fmu("SwarmController", fmu_dir, {**JACOBIAN, "obstacles": 3}))
    rng = np.random.default_rng(3)
    q = np.array([40, 14, 44, 15, 56, 14, 64, 14, 40, 24, 48, 24, 56, 24, 92, 30], dtype=float)
    dq = rng.normal(scale=0.5, size=16)
    ctrl.init(q_r=q, dq_r=dq, X_l_delayed=[5.2, 2.0, 4.0], dX_l_delayed=[0.1, 0.0, -0.2], Theta_hat_r_0=0.5)
    K = ctrl.get("K_r").reshape(16, 32)
    x = np.concatenate([q, dq])
    expected = np.empty_like(K)
    for j in range(32):
        step = 1e-5 * max(1.0, abs(x[j]))
        u = []
        for sign in (1.0, -1.0):
            moved = x.copy()
            moved[j] += sign * step
            ctrl.set(q_r=moved[:16], dq_r=moved[16:])
            u.append(ctrl.get("u_r"))
        expected[:, j] = (u[0] - u[1]) / (2 * step)
    assert np.abs(expected).max() > 10.0  # the collision band's stiffness is in it
    assert np.allclose(K, expected, rtol=1e-4, atol=1e-5 * np.abs(expected).max())


@pytest.mark.parametrize("fmi_version", [2, 3], ids=["fmi2", "fmi3"])
def test_the_swarm_plant_steps_exactly_for_the_feedback_of_k_r_and_holds_without_it(slave, fmu_dir, fmi_version):
    """SwarmPlant built with K_r (FMI 2.0 and 3.0): one step against an ODE solver of m ddq + c dq = u_r + K_r (x -
    x_k); with K_r all zero, bit for bit the plant without K_r."""
    from scipy.integrate import solve_ivp

    rng = np.random.default_rng(4)
    q0, dq0, u = rng.normal(size=16), rng.normal(size=16), rng.normal(size=16)
    K = rng.normal(scale=10.0, size=(16, 32))
    m, c, h = 2.0, 1.0, 0.04
    with_k, without_k = (build_fmu("SwarmPlant", fmu_dir, s, fmi_version=fmi_version) for s in (JACOBIAN, None))
    plant = slave(with_k, "with").init(q_r_0=q0, dq_r_0=dq0, m=m, c=c)
    plant.set(u_r=u, K_r=K.ravel())
    plant.step(h)
    x0 = np.concatenate([q0, dq0])
    sol = solve_ivp(lambda s, x: np.concatenate([x[16:], (u + K @ (x - x0) - c * x[16:]) / m]), (0.0, h), x0,
                    method="DOP853", rtol=1e-13, atol=1e-13)
    assert np.allclose(np.concatenate([plant.get("q_r"), plant.get("dq_r")]), sol.y[:, -1], rtol=1e-9, atol=1e-11)
    held, zero = (slave(path, name).init(q_r_0=q0, dq_r_0=dq0, m=m, c=c)
                  for path, name in ((without_k, "held"), (with_k, "zero")))
    for one in (held, zero):
        one.set(u_r=u)
        one.step(h)
    assert np.array_equal(held.outputs(), zero.outputs())


@pytest.mark.parametrize("fmi_version", [2, 3], ids=["fmi2", "fmi3"])
def test_the_jacobian_builds_run_in_a_native_host_in_and_out_of_process_alike(hosts, fmu_dir, tmp_path, fmi_version):
    """SwarmPlant and SwarmController built with K_r in a C host (a clean environment): every output, K_r's 512
    among the controller's 592, the same bit for bit in process and out of process."""
    cases = [Case(build_fmu(t, fmu_dir, {**JACOBIAN, **extra}, fmi_version=fmi_version), tmp_path)
             for t, extra in (("SwarmPlant", {}), ("SwarmController", {"obstacles": 3}))]
    args = ["--runs", "2", *sum((c.args() for c in cases), [])]
    seen = []
    for mode in ("0", "1"):
        done = run_host(hosts[fmi_version], args, {**CLEAN, "HSI_COSIM_OUT_OF_PROCESS": mode})
        assert done.returncode == 0, done.stderr[-2000:]
        seen.append(rows(done.stdout))
    assert seen[0]["SwarmController", 1].size == 592 and np.all(np.isfinite(seen[0]["SwarmController", 1]))
    assert seen[0].keys() == seen[1].keys()
    assert all(np.array_equal(seen[0][k], seen[1][k]) for k in seen[0])


def test_the_interface_jacobian_bounds_the_paper_loop_at_twice_the_holds_largest_step(fmu_dir):
    """scenarios/paper_jacobian.json at 20 ms stays bounded past 83.3 s, where the robots' collision band makes the
    swarm loop stiff and the held u_r at 20 ms diverges (docs/verification.md, "Coupling orders")."""
    def run(path, overrides):
        sc = scenario.load(path, {"experiment.stop_time": 86.0, "experiment.output_interval": 0.1, **overrides},
                           fmu_dir)
        return simulate(sc)

    jacobian = run(SCENARIOS / "paper_jacobian.json", {})
    assert not jacobian.info.partial and np.abs(jacobian.trajectory.error).max() < 100.0  # bench_coupling's bound
    held = run(PAPER, {"experiment.step": 0.02})
    assert held.info.partial or np.abs(held.trajectory.error).max() > 100.0
