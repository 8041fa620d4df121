"""Coupling orders (hsi_cosim/engine/coupling.py) against the schemes they make of a known system, and the FMUs'
use of input derivatives against exact answers."""
import math

import numpy as np
import pytest

from components import swarm
from hsi_cosim.engine.graph import Connection
from hsi_cosim.engine.master import CoSimulation, Experiment, InstanceSetup
from hsi_cosim.engine.observers import Recorder
from hsi_cosim.engine.signals import Signal


def loop(test_fmus, integrator: str, coupling: str, a=2.0, h=0.01, stop=1.0):
    """x' = -a x as an integrator and a gain in its feedback loop; the gain's output into the integrator with
    the coupling order given. The integrator's state at every point."""
    target = "integ.u[1]" if integrator == "hsi_test_ramp_integrator" else "integ.u"
    inst = [InstanceSetup("gain", str(test_fmus["hsi_test_gain"]), {"k": -a}),
            InstanceSetup("integ", str(test_fmus[integrator]), {"x0": 1.0})]
    source = "integ.y[1]" if integrator == "hsi_test_ramp_integrator" else "integ.y"
    conns = [Connection(Signal.parse(source), Signal.parse("gain.u")),
             Connection(Signal.parse("gain.y"), Signal.parse(target), coupling)]
    sim = CoSimulation(inst, conns, Experiment(0.0, stop, h), observe=[Signal.parse(source)])
    rec = Recorder([Signal.parse(source)], h)
    info = sim.run([rec])
    assert info.error is None, info.error
    return rec.data()[1][:, 0]


def adams_bashforth(a: float, h: float, steps: int, order: int) -> np.ndarray:
    """x' = -a x by Adams-Bashforth of the given order, starting with the lower orders (as the coupling does)."""
    x = [1.0]
    weights = {1: [1.0], 2: [1.5, -0.5], 3: [23 / 12, -16 / 12, 5 / 12]}
    for k in range(steps):
        w = weights[min(order, k + 1)]
        x.append(x[-1] + h * sum(wi * (-a * x[-1 - i]) for i, wi in enumerate(w)))
    return np.array(x)


@pytest.mark.parametrize("coupling,order", [("hold", 1), ("linear", 2), ("quadratic", 3)])
def test_an_interpolating_integrator_makes_the_coupling_an_adams_bashforth_scheme(test_fmus, coupling, order):
    """With the input's derivatives from the last points, the integrator integrates the extrapolation exactly:
    Gauss-Seidel then is explicit Euler (hold), AB2 (linear) and AB3 (quadratic), to rounding."""
    x = loop(test_fmus, "hsi_test_ramp_integrator", coupling)
    assert np.allclose(x, adams_bashforth(2.0, 0.01, 100, order), rtol=1e-12, atol=1e-15)


def test_an_integrator_without_input_derivatives_gets_the_value_at_the_point(test_fmus):
    """The scalar integrator takes no derivatives: the master can give it only u_k, whatever the coupling
    (a step mean would shift a sampling block's samples), so Gauss-Seidel stays explicit Euler."""
    x = loop(test_fmus, "hsi_test_integrator", "linear")
    assert np.allclose(x, adams_bashforth(2.0, 0.01, 100, 1), rtol=1e-12, atol=1e-15)


def test_the_continuous_variant_is_continuous_at_the_points(test_fmus):
    """Busch's extrapolated interpolation: each step's line starts where the last ended and ends at
    2 u_k - u_(k-1). On the integrator: x_(k+1) = x_k + h (start_k + end_k)/2, start_(k+1) = end_k."""
    a, h = 2.0, 0.01
    x = loop(test_fmus, "hsi_test_ramp_integrator", "continuous", a=a, h=h)
    ref, end, previous = [1.0], None, None
    for _ in range(100):
        u = -a * ref[-1]
        start = u if previous is None else end  # the last step's end
        end = u if previous is None else 2 * u - previous
        ref.append(ref[-1] + h * (start + end) / 2)
        previous = u
    assert np.allclose(x, ref, rtol=1e-12, atol=1e-15)


def test_the_swarm_plant_integrates_a_polynomial_input_exactly(slave):
    """SwarmPlant with input derivatives: the exact response of m q'' + c q' = u + du s + d2u s^2/2 (closed form
    by the augmented matrix exponential, checked against an ODE solver to 1e-12)."""
    from scipy.integrate import solve_ivp

    plant = slave("SwarmPlant").init(q_r_0=0.0, dq_r_0=0.0)
    u, du, d2u = 0.7, -3.0, 11.0
    plant.set(u_r=u, u_e=0.0)
    vrs = [plant.vr[f"u_r[{i}]"] for i in range(1, 17)]
    plant.fmu.setRealInputDerivatives(vrs, [1] * 16, [du] * 16)
    plant.fmu.setRealInputDerivatives(vrs, [2] * 16, [d2u] * 16)
    h = 0.05
    plant.step(h)
    sol = solve_ivp(lambda t, x: [x[1], (u + du * t + 0.5 * d2u * t * t - 1.0 * x[1]) / 2.0], (0, h), [0.0, 0.0],
                    rtol=1e-13, atol=1e-15)
    assert np.allclose(plant.get("q_r"), sol.y[0, -1], rtol=1e-10, atol=1e-14)
    assert np.allclose(plant.get("dq_r"), sol.y[1, -1], rtol=1e-10, atol=1e-14)
    plant.step(h)  # derivatives hold for one step: the next is a zero-order hold again
    P, G = swarm.zoh_matrices(2.0, 1.0, h)
    expected = P @ [sol.y[0, -1], sol.y[1, -1]] + G * u
    assert np.allclose(plant.get("q_r"), expected[0], rtol=1e-12)


def test_derivatives_of_a_variable_that_is_not_an_input_are_refused(slave):
    """FMI defines input derivatives for inputs only: a list with an output in it is refused (fmi2Error) and
    nothing of it is kept, and derivatives given for one step are gone at the next (the step after is held)."""
    from fmpy.fmi1 import FMICallException

    plant = slave("SwarmPlant").init(q_r_0=0.0, dq_r_0=0.0)
    plant.set(u_r=0.7, u_e=0.0)
    vrs = [plant.vr[f"u_r[{i}]"] for i in range(1, 17)]
    with pytest.raises(FMICallException):
        plant.fmu.setRealInputDerivatives([*vrs, plant.vr["q_r[1]"]], [1] * 17, [5.0] * 17)
    h = 0.05
    plant.step(h)
    P, G = swarm.zoh_matrices(2.0, 1.0, h)
    assert np.allclose(plant.get("q_r"), G[0] * 0.7, rtol=1e-12)  # held: the refused list gave nothing
    plant.fmu.setRealInputDerivatives(vrs, [1] * 16, [5.0] * 16)
    plant.step(h)
    x = np.array([G[0] * 0.7, G[1] * 0.7])
    moving = P @ x + G * 0.7 + swarm.hold_matrices(2.0, 1.0, h)[:, 1] * 5.0
    assert np.allclose(plant.get("q_r"), moving[0], rtol=1e-10)
    plant.step(h)  # no derivatives given: the last ones no longer count
    assert np.allclose(plant.get("q_r"), (P @ moving + G * 0.7)[0], rtol=1e-10)


def test_the_arm_integrates_its_inputs_polynomials_at_each_stage(slave):
    """MasterArm with the torque's derivative: its RK4 stages see u(s) at their own times, so one step of 1 ms
    agrees with a fine reference integration of the moving torque far better than the held one does."""
    from scipy.integrate import solve_ivp

    from components import phantom_omni as omni

    arm = slave("MasterArm")
    arm.init(u_l=[0.2, -0.1, 0.05], F_l=[0.0, 0.0, 0.0])
    th = arm.get("Theta_l")
    x0 = np.concatenate([arm.get("q_l"), arm.get("dq_l")])
    u0, du = np.array([0.2, -0.1, 0.05]), np.array([40.0, -25.0, 30.0])
    vrs = [arm.vr[f"u_l[{i}]"] for i in (1, 2, 3)]
    arm.fmu.setRealInputDerivatives(vrs, [1, 1, 1], du.tolist())
    h = 0.02
    arm.step(h)
    l1, l2 = 25.0, 25.0
    sol = solve_ivp(lambda t, x: omni.state_derivative(x, u0 + du * t, np.zeros(3), th, l1, l2), (0, h), x0,
                    rtol=1e-12, atol=1e-14)
    moving = np.concatenate([arm.get("q_l"), arm.get("dq_l")])
    held = solve_ivp(lambda t, x: omni.state_derivative(x, u0, np.zeros(3), th, l1, l2), (0, h), x0,
                     rtol=1e-12, atol=1e-14).y[:, -1]
    error = np.abs(moving - sol.y[:, -1]).max()
    assert error < 1e-3 * np.abs(held - sol.y[:, -1]).max() and math.isfinite(error)


@pytest.mark.parametrize("interpolating", [False, True])
def test_the_master_controller_integrates_13_by_the_trapezoidal_rule(slave, interpolating):
    """MasterController over one step against the law of components.controllers: with the inputs held, Euler
    (exact for them); given their derivatives, Theta_hat(t + h) = Theta_hat(t) + h/2 (rate(t) + rate(t + h)),
    the second rate at the inputs set at t + h, and u_l there the law at that estimate."""
    from components.controllers import MasterLaw

    ctrl = slave("MasterController")
    gains = {"alpha": 10.0, "k_t": 1.2, "k_s": 0.8, "k_p": 1.1, "k_d": 0.9, "Gamma_l": 0.5, "l1": 25.0, "l2": 24.0}
    law = MasterLaw(10.0, 1.2, 0.8, 1.1, 0.9, np.full(8, 0.5), 25.0, 24.0)
    th0 = np.linspace(-3.0, 4.0, 8)
    start = {"q_l": [-0.2, 0.1, 0.2], "dq_l": [0.3, -0.1, 0.2], "X_r_delayed": [300.0, 50.0, 80.0],
             "dX_r_delayed": [2.0, -1.0, 3.0]}
    ctrl.init(Theta_hat_l_0=th0.tolist(), **gains, **start)
    rates = {"q_l": [0.3, -0.1, 0.2], "dq_l": [4.0, 2.0, -3.0], "X_r_delayed": [20.0, -10.0, 30.0],
             "dX_r_delayed": [1.0, 0.5, -2.0]}
    if interpolating:
        vrs = [ctrl.vr[f"{name}[{i}]"] for name in rates for i in (1, 2, 3)]
        ctrl.fmu.setRealInputDerivatives(vrs, [1] * 12, [v for values in rates.values() for v in values])
    h = 0.02
    ctrl.step(h)
    end = {name: np.array(start[name]) + h * np.array(rates[name]) for name in start}
    ctrl.set(**end)

    def rate(inputs):
        return law.evaluate(*(np.asarray(inputs[k]) for k in start), th0).dtheta
    expected = th0 + h / 2 * (rate(start) + rate(end)) if interpolating else th0 + h * rate(start)
    assert np.allclose(ctrl.get("Theta_hat_l"), expected, rtol=1e-13, atol=1e-13)
    u = law.evaluate(*(end[k] for k in start), expected).u
    assert np.allclose(ctrl.get("u_l"), u, rtol=1e-12, atol=1e-12)


def test_the_human_gives_dF_l_dt_for_its_inputs_derivatives(slave, tmp_path):
    """HumanOperator's output derivative (fmi2GetRealOutputDerivatives, served by the FMU's binary) against a
    forward difference of F_l over a step of 1e-7 s with the inputs moved along their derivatives: the spring,
    the damper, the negative damping and the force's cosine; 0 in free motion; a target dragged as an input,
    moving; a force table's slope; an order above maxOutputDerivativeOrder refused with one line."""
    from fmpy.fmi1 import FMICallException

    human = slave("HumanOperator")
    human.init(K=2.0, B=1.5, B_neg=0.4, F_ext=[0.3, -0.2, 0.1], f_ext=0.7, schedule="0.5: 8, 2, 4")
    F_vrs = [human.vr[f"F_l[{i}]"] for i in (1, 2, 3)]
    assert human.fmu.getRealOutputDerivatives(F_vrs, [1, 1, 1]) == [0.0, 0.0, 0.0]  # free motion
    human.step(0.6)
    X, dX, rX, rdX = (np.array(v) for v in ([7.0, 2.5, 3.0], [0.1, -0.2, 0.3], [0.4, 0.1, -0.3], [2.0, -1.0, 0.5]))
    human.set(X_l=X, dX_l=dX)
    vrs = [human.vr[f"{name}[{i}]"] for name in ("X_l", "dX_l") for i in (1, 2, 3)]
    human.fmu.setRealInputDerivatives(vrs, [1] * 6, [*rX, *rdX])
    F0, dF = human.get("F_l"), np.array(human.fmu.getRealOutputDerivatives(F_vrs, [1, 1, 1]))
    eps = 1e-7
    human.step(eps)
    human.set(X_l=X + eps * rX, dX_l=dX + eps * rdX)
    assert np.allclose((human.get("F_l") - F0) / eps, dF, rtol=1e-6, atol=1e-6)
    w = 2 * math.pi * 0.7
    expected = -2.0 * rX + (0.4 - 1.5) * rdX + w * math.cos(w * 0.6) * np.array([0.3, -0.2, 0.1])
    assert np.allclose(dF, expected, rtol=1e-12)
    with pytest.raises(FMICallException):
        human.fmu.getRealOutputDerivatives(F_vrs, [2, 2, 2])
    assert any("order 2 asked" in m and "maxOutputDerivativeOrder" in m for m in human.messages)

    dragged = slave("HumanOperator", "dragged")  # X_d the input X_target, moving too: from t = 0
    dragged.init(K=2.0, B=1.5, target_source="input")
    rT = np.array([-0.6, 0.2, 0.9])
    dragged.set(X_l=X, dX_l=dX, X_target=[8.0, 2.0, 4.0])
    target_vrs = [dragged.vr[f"X_target[{i}]"] for i in (1, 2, 3)]
    dragged.fmu.setRealInputDerivatives(vrs + target_vrs, [1] * 9, [*rX, *rdX, *rT])
    dragged.get("F_l")
    expected = 2.0 * (rT - rX) - 1.5 * rdX
    assert np.allclose(dragged.fmu.getRealOutputDerivatives(F_vrs, [1, 1, 1]), expected, rtol=1e-12)

    table = tmp_path / "force.csv"
    table.write_text("t,Fx,Fy,Fz\n0,0,0,0\n1,2,-4,6\n")
    recorded = slave("HumanOperator", "recorded")
    recorded.init(force_table=str(table))
    recorded.step(0.25)
    assert recorded.fmu.getRealOutputDerivatives(F_vrs, [1, 1, 1]) == [2.0, -4.0, 6.0]



def test_the_output_derivatives_follow_every_change_after_they_were_computed(slave):
    """Given input derivatives, the human computes dF_l/dt with F_l, and the binary serves it without Python until
    something changes: derivatives given after that getReal, and a step (whose input derivatives are then gone),
    each give the derivative of the new point."""
    human = slave("HumanOperator")
    human.init(K=2.0, B=1.5, schedule="0: 8, 2, 4")
    F_vrs = [human.vr[f"F_l[{i}]"] for i in (1, 2, 3)]
    X_vrs, dX_vrs = ([human.vr[f"{name}[{i}]"] for i in (1, 2, 3)] for name in ("X_l", "dX_l"))
    rX, rdX = np.array([0.4, 0.1, -0.3]), np.array([2.0, -1.0, 0.5])

    def rates() -> np.ndarray:
        return np.array(human.fmu.getRealOutputDerivatives(F_vrs, [1, 1, 1]))

    human.set(X_l=[7.0, 2.5, 3.0], dX_l=[0.1, -0.2, 0.3])
    human.fmu.setRealInputDerivatives(X_vrs, [1] * 3, rX.tolist())
    human.get("F_l")  # F_l, and dF_l/dt with it
    assert np.allclose(rates(), -2.0 * rX, rtol=1e-12)
    human.fmu.setRealInputDerivatives(dX_vrs, [1] * 3, rdX.tolist())  # more of them, no getReal between
    assert np.allclose(rates(), -2.0 * rX - 1.5 * rdX, rtol=1e-12)
    human.step(0.01)
    assert np.array_equal(rates(), np.zeros(3))  # held inputs on a segment of the schedule


def test_an_input_from_an_fmu_with_output_derivatives_is_extrapolated_from_its_slope(test_fmus):
    """A source that switches on at 0.3 s (y = 2 + 5 (t - 0.3)) and gives dy/dt into the integrator: the master
    passes that derivative, not the difference of the last points, so the integral is exact to rounding, the
    switch included; extrapolated from the differences it would be off by c h / 2 from the switch on."""
    h, t_s, c, b = 0.1, 0.3, 2.0, 5.0
    inst = [InstanceSetup("src", str(test_fmus["hsi_test_step_source"]), {"t_s": t_s, "c": c, "b": b}),
            InstanceSetup("integ", str(test_fmus["hsi_test_ramp_integrator"]), {"x0": 0.0})]
    conns = [Connection(Signal.parse("src.y[1]"), Signal.parse("integ.u[1]"), "linear")]
    sim = CoSimulation(inst, conns, Experiment(0.0, 1.0, h), observe=[Signal.parse("integ.y[1]")])
    rec = Recorder([Signal.parse("integ.y[1]")], h)
    assert sim.run([rec]).error is None
    times, x = rec.data()[0], rec.data()[1][:, 0]
    s = np.maximum(times - t_s, 0.0)
    assert np.allclose(x, c * s + b * s * s / 2, rtol=1e-12, atol=1e-12)


def test_a_linear_transfer_sends_the_values_and_their_differences_or_the_sources_derivatives():
    """LinearTransfer against its definition, over points of random outputs: u_k = y[sources]; du the source's
    derivative dy where derived, from the first point on, else (u_k - u_(k-1))/H, 0 at the first point."""
    from hsi_cosim.engine.coupling import LinearTransfer
    from hsi_cosim.engine.fmu2 import RateBuffers, ValueBuffers

    class Recorder:  # an FMU instance's side of the transfer: what the FMI calls would send
        def __init__(self):
            self.sent, self.rates = [], []

        def buffers(self, names, over=None):
            return ValueBuffers.of(list(range(len(names))), over)

        def rate_buffers(self, names, order, over=None):
            return RateBuffers.of(list(range(len(names))), over, orders=None)

        def send(self, buf):
            self.sent.append(buf.view.copy())

        def send_rates(self, buf):
            self.rates.append(buf.view.copy())

    rng = np.random.default_rng(3)
    H, n_y = 0.005, 7
    y_dy = np.zeros(2 * n_y)
    sources, derived = np.array([4, 0, 6, 2, 5]), np.array([False, True, False, True, False])
    fmu = Recorder()
    transfer = LinearTransfer(fmu, sources, [f"u{i}" for i in range(5)], H, y_dy, derived)
    points = []
    for _ in range(5):
        y_dy[:] = rng.normal(size=2 * n_y)
        points.append(y_dy.copy())
        transfer.apply(y_dy[:n_y])
    for k, p in enumerate(points):
        u, dy = p[:n_y][sources], p[n_y:][sources]
        assert np.array_equal(fmu.sent[k], u)
        difference = np.zeros(5) if k == 0 else (u - points[k - 1][:n_y][sources]) / H
        assert np.allclose(fmu.rates[k], np.where(derived, dy, difference), rtol=1e-12, atol=0.0)
        assert np.array_equal(fmu.rates[k][derived], dy[derived])  # passed on exactly
