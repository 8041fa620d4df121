"""The FMUs through FMPy: validation, ModelStructure, numbers against the model library, state, errors."""
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.validation import validate_fmu

from components import phantom_omni as omni
from components import swarm
from components.controllers import MasterLaw, SwarmLaw
from components.delay import DelayBuffer
from components.fmus.hsi_swarm_controller import SwarmController
from components.tasks import AutonomousTasks, parse_tasks
from fmu_build import FMU_TYPES, build_all, build_fmu

Q_R = np.array([40, 14, 48, 14, 56, 14, 64, 14, 40, 24, 48, 24, 56, 24, 64, 24], float)
PHYSICAL_BASES = {"X_l", "dX_l", "F_l", "q_l", "dq_l", "u_l", "q_r", "dq_r", "u_r", "u_e", "T", "K", "B", "m", "c"}


def all_fmus(fmu_dir):
    return build_all(fmu_dir)  # the default structures (already built: returns the cached files)


def test_every_fmu_validates(fmu_dir, tmp_path):
    paths = all_fmus(fmu_dir) + [build_fmu("SwarmController", tmp_path, {"robots": 16, "dims": 3, "obstacles": 1}),
                                 build_fmu("SwarmPlant", tmp_path, {"robots": 16, "dims": 3})]
    mds = [read_model_description(str(p)) for p in paths]
    assert [md.modelName for md in mds] == [*FMU_TYPES, "SwarmController", "SwarmPlant"]
    sizes = [sum(v.name.startswith("q_r[") for v in md.modelVariables) for md in mds[-2:]]
    assert sizes == [48, 48]  # 16 robots in R^3 as 48 scalar inputs / outputs
    for path in paths:
        assert validate_fmu(str(path)) == [], path.name


def test_model_descriptions_say_what_the_blocks_are(fmu_dir):
    for path in all_fmus(fmu_dir):
        md = read_model_description(str(path))
        assert md.coSimulation.canGetAndSetFMUstate and not md.coSimulation.needsExecutionTool
        for v in md.modelVariables:
            assert v.description, v.name
            assert v.variability is not None, v.name
            if v.name.split("[")[0] in PHYSICAL_BASES:
                assert v.unit, v.name
        knowns = [v.name for v in md.modelVariables if v.causality == "input"]

        def listed(unknowns, knowns):  # FMI: no dependencies attribute means every known
            return {u.variable.name: knowns if u.dependencies is None else [d.name for d in u.dependencies]
                    for u in unknowns}

        deps = listed(md.outputs, knowns)
        init = listed(md.initialUnknowns, knowns + [v.name for v in md.modelVariables if v.causality == "parameter"])
        if md.modelName in ("MasterArm", "SwarmPlant", "DelayLine"):
            assert all(d == [] for d in deps.values()), md.modelName  # no direct feedthrough
        if md.modelName == "DelayLine":
            assert "u[2]" in init["y[2]"]
        if md.modelName == "SwarmPlant":  # element by element: O(n) entries, not O(n^2)
            assert init["q_r[3]"] == ["q_r_0[3]"] and init["Theta_r[3]"] == ["m[2]"] and init["Theta_r[17]"] == [
                "c[1]"]
        if md.modelName == "SwarmController":
            assert deps["X_r[1]"] == [f"q_r[{i}]" for i in range(1, 17)]
            assert "X_l_delayed[1]" in deps["u_r[1]"] and "dq_r[1]" in deps["dX_r[3]"]
        if md.modelName == "MasterController":
            every_input = {f"{b}[{i}]" for b in ("q_l", "dq_l", "X_r_delayed", "dX_r_delayed") for i in (1, 2, 3)}
            assert set(deps["u_l[1]"]) == every_input
            # the trapezoidal rule's second half is the law's at the inputs of the step's end (adaptive.py)
            assert set(deps["Theta_hat_l[1]"]) == every_input
            assert not every_input & set(init["Theta_hat_l[1]"])  # Theta_hat_l_0 at initialization


def test_docstrings_list_the_interface():
    from components.fmus.hsi_swarm_plant import SwarmPlant

    doc = SwarmController.__doc__
    assert "input q_r[16] [m]" in doc and "feedthrough from q_r" in doc
    assert "Theta_hat_r[32]: Adaptive estimate Theta_hat_r, eq. (13); feedthrough from q_r" in doc
    assert "output q_r[16] [m]: Robot positions q_r; no direct feedthrough" in SwarmPlant.__doc__


def test_human_operator_against_model(any_slave):
    s = any_slave("HumanOperator").init(K=2.0, B=0.5, schedule="1: 8, 2, 4")
    X, dX = np.array([1.0, 2.0, 3.0]), np.array([0.1, 0.2, 0.3])
    s.set(X_l=X, dX_l=dX)
    assert np.all(s.get("F_l") == 0.0)  # free motion before t = 1
    for _ in range(10):
        s.step(0.1)
    s.set(X_l=X, dX_l=dX)
    assert np.allclose(s.get("F_l"), 2.0 * (np.array([8, 2, 4]) - X) - 0.5 * dX)


def test_human_operator_follows_an_input_target_when_asked(any_slave):
    s = any_slave("HumanOperator").init(K=2.0, B=0.5, target_source="input", X_target=[3.0, 4.0, 5.0])
    X, dX = np.array([1.0, 2.0, 3.0]), np.array([0.1, 0.2, 0.3])
    s.set(X_l=X, dX_l=dX)
    assert np.allclose(s.get("F_l"), 2.0 * (np.array([3.0, 4.0, 5.0]) - X) - 0.5 * dX)  # no free motion
    s.set(X_target=[0.0, 0.0, 0.0])
    assert np.allclose(s.get("F_l"), 2.0 * -X - 0.5 * dX)  # X_target feeds through


def test_master_arm_against_model(any_slave):
    q0 = np.array([-0.2, 0.1, 0.2])
    s = any_slave("MasterArm").init(q_l_0=q0)
    u, F = np.array([0.5, -1.0, 2.0]), np.array([1.0, 0.5, -0.5])
    s.set(u_l=u, F_l=F)
    assert np.allclose(s.get("X_l"), omni.f_l(q0, 25, 25))
    th = omni.theta_l(omni.OmniParameters())
    x = np.concatenate([q0, np.zeros(3)])
    from components.integrators import rk4_integrate

    for _ in range(5):
        s.step(0.01)
        x = rk4_integrate(lambda t, x: omni.state_derivative(x, u, F, th, 25, 25), 0, x, 0.01, 1e-3)
    assert np.allclose(s.get("q_l"), x[:3], rtol=1e-12) and np.allclose(s.get("dq_l"), x[3:], rtol=1e-12)
    assert np.allclose(s.get("dX_l"), omni.J_l(x[:3], 25, 25) @ x[3:])
    assert np.allclose(s.get("Theta_l"), th)


# Distinct gains, so that two swapped on the way into a kernel cannot pass unnoticed.
GAINS = {"alpha": 9.0, "k_t": 1.3, "k_s": 0.7, "k_p": 2.1, "k_d": 0.45}


def test_master_controller_against_model(any_slave):
    s = any_slave("MasterController").init(**GAINS)
    q, dq, Xr, dXr = np.array([-0.2, 0.1, 0.2]), np.array([0.1, 0.0, -0.1]), np.array([52, 19, 52.5]), np.zeros(3)
    s.set(q_l=q, dq_l=dq, X_r_delayed=Xr, dX_r_delayed=dXr)
    law = MasterLaw(*GAINS.values(), np.full(8, 0.01), 25.0, 25.0)
    out = law.evaluate(q, dq, Xr, dXr, np.zeros(8))
    assert np.allclose(s.get("u_l"), out.u) and np.allclose(s.get("e_l"), out.e)
    s.step(0.01)
    assert np.allclose(s.get("Theta_hat_l"), 0.01 * out.dtheta)  # (13) over one step with held inputs


def test_delay_line_against_model(any_slave):
    s = any_slave("DelayLine").init(T=0.03)
    buf = DelayBuffer(0.03, 6)
    buf.reset(0.0, np.zeros(6))
    for k in range(20):
        u = np.arange(6) + k
        s.set(u=u)
        buf.push(k * 0.01, u)
        s.step(0.01)
        assert np.allclose(s.get("y"), buf.value((k + 1) * 0.01 - 0.03))
    assert np.allclose(s.get("y"), np.arange(6) + 17)  # u(t - T) exactly: T = 3 steps


def test_swarm_plant_against_model(any_slave):
    s = any_slave("SwarmPlant").init(q_r_0=Q_R)
    u = np.linspace(-1, 1, 16)
    s.set(u_r=u, u_e=0.5)
    s.step(0.1)
    q, dq = swarm.ZohSwarm(np.full(8, 2.0), np.full(8, 1.0), 2).step(Q_R, np.zeros(16), u + 0.5, 0.1)
    assert np.allclose(s.get("q_r"), q) and np.allclose(s.get("dq_r"), dq)


def test_swarm_controller_against_model(any_slave):
    s = any_slave("SwarmController").init(**GAINS, w_spread=1.7, w_c=11.0)
    dq, Xl, dXl = np.full(16, 0.1), np.array([5.0, 2.0, 4.0]), np.array([0.0, 0.1, 0.0])
    s.set(q_r=Q_R, dq_r=dq, X_l_delayed=Xl, dX_l_delayed=dXl)
    auto = AutonomousTasks(2, 1.7, np.array([[110, 40], [75, -2], [150, -5]], float), np.array([22.0, 8, 8]),
                           np.array([16.0, 5, 5]), np.array([228.0, 39, 39]), 5.0, 3.0, 11.0)
    law = SwarmLaw(*GAINS.values(), np.full(32, 0.01), parse_tasks("mean_x mean_y variance", 2), 2, auto)
    out = law.evaluate(Q_R, dq, Xl, dXl, np.zeros(32))
    assert np.allclose(s.get("u_r"), out.u, rtol=1e-10, atol=1e-12) and np.allclose(s.get("X_r"), [52.0, 19.0, 52.5])
    assert s.get("d_robot_min")[0] == pytest.approx(8.0)
    nearest = [np.hypot(110 - 64, 40 - 24), np.hypot(75 - 64, 16), np.hypot(150 - 64, 19)]
    assert np.allclose(s.get("d_obstacle_min"), nearest)


INPUTS = {
    "HumanOperator": {"X_l": [1, 2, 3], "dX_l": [0.1, 0, 0]},
    "MasterArm": {"u_l": [0.5, -1, 2], "F_l": [1, 0.5, -0.5]},
    "MasterController": {"q_l": [-0.2, 0.1, 0.2], "dq_l": [0.1, 0, -0.1], "X_r_delayed": [52, 19, 52.5]},
    "DelayLine": {"u": [1, 2, 3, 4, 5, 6]},
    "NetworkChannel": {"u": [1, 2, 3, 4, 5, 6]},
    "SwarmController": {"q_r": Q_R, "dq_r": 0.1, "X_l_delayed": [5, 2, 4]},
    "SwarmPlant": {"u_r": 0.3},
    "DeviceBridge": {"u_l": [0.1, -0.2, 0.3]},  # no device answers: every step holds the start state
    "RosDevice": {"u_l": [0.1, -0.2, 0.3]},  # no driver answers: every step holds the start state, zero force
    "RosSwarm": {"u_r": 0.3},  # no robot answers (free running): every step holds q_r_0, zero commands
    "PdMasterController": {"q_l": [-0.2, 0.1, 0.2], "dq_l": [0.1, 0, -0.1], "X_r_delayed": [52, 19, 52.5]},
    "PdSwarmController": {"q_r": Q_R, "dq_r": 0.1, "X_l_delayed": [5, 2, 4], "F_c": [0.5, 0, -1]},
    "WaveEncoder": {"dX": [0.1, -0.2, 0.3], "X": [5, 2, 4], "w_in": [0.2, 0.1, -0.1, 5.5, 2.5, 4.5, 0.01, 0.02]},
    "TdpaPort": {"u": [1, 2, -1], "dq": [0.5, 1, 0.2], "E_remote": 0.001},
}


STATE_PARAMETERS = {  # a delay that buffers; for the channel, the random generator too; a drift correction
    "WaveEncoder": {"lambda_drift": 0.5},
    "DelayLine": {"T": 0.02},
    "DeviceBridge": {"timeout": 0.001, "link_timeout": 0.001},  # lost at the first step's end, whatever the clock
    "RosSwarm": {"connect_timeout": 0.01, "domain_id": 230},
    "RosDevice": {"connect_timeout": 0.01, "domain_id": 231},
    "NetworkChannel": {"T": 0.02, "jitter": "uniform", "jitter_scale": 0.03, "order": "reorder",
                       "loss": "bernoulli", "p_loss": 0.3, "seed": 5},
}


@pytest.mark.parametrize("fmu_type", FMU_TYPES)
def test_state_get_set_restores_everything(any_slave, fmu_type):
    s = any_slave(fmu_type).init(**STATE_PARAMETERS.get(fmu_type, {}))

    def run(k):
        values = []
        for i in range(k):
            s.set(**{b: np.asarray(v, float) * (1 + 0.1 * (s.t + i)) for b, v in INPUTS[fmu_type].items()})
            s.step(0.01)
            values.append(s.outputs())
        return np.array(values)

    run(3)
    state, t = s.get_state(), s.t
    first = run(4)
    s.set_state(state)
    s.t = t
    assert np.array_equal(run(4), first)
    s.set_state(s.deserialize(s.serialize(state)))
    s.t = t
    assert np.array_equal(run(4), first)
    s.free_state(state)


def test_two_delay_lines_and_all_fmus_in_one_process(slave, fmu_dir):
    others = [slave(t, f"i_{t}").init(**INPUTS[t]) for t in FMU_TYPES if t != "DelayLine"]
    a = slave("DelayLine", "delay_a").init(T=0.01)
    b = slave("DelayLine", "delay_b").init(T=0.05)
    for k in range(10):
        for d, scale in ((a, 1.0), (b, -2.0)):
            d.set(u=np.full(6, scale * k))
            d.step(0.01)
        for o in others:
            o.step(0.01)
    assert np.allclose(a.get("y"), 9.0) and np.allclose(b.get("y"), -2.0 * 5)


@pytest.mark.parametrize("fmu_type,values,expected", [
    ("DelayLine", {"T": -0.3}, "parameter T: must be >= 0"),
    ("SwarmController", {"r_o[1]": 30.0}, "r_o[1]: must be < R_o[1]"),
    ("SwarmController", {"tasks": "mean_x variance"}, "parameter tasks: must give m = 3"),
    ("MasterArm", {"l1": float("nan")}, "parameter l1: must be finite"),
    ("MasterController", {"k_p": 0.0}, "parameter k_p: must be > 0"),
    ("HumanOperator", {"schedule": "5: 1, 2"}, "parameter schedule"),
    ("HumanOperator", {"target_source": "mouse"}, "parameter target_source: must be 'schedule' or 'input'"),
])
def test_nonsense_parameters_are_refused_with_a_message(slave, fmu_type, values, expected):
    s = slave(fmu_type)
    for name, value in values.items():
        if isinstance(value, str):
            s.fmu.setString([s.vr[name]], [value])
        else:
            s.fmu.setReal([s.vr[name]], [value])
    s.fmu.enterInitializationMode()
    with pytest.raises(FMICallException):
        s.fmu.exitInitializationMode()
    assert any(expected in m for m in s.messages), s.messages


def test_a_swarm_of_one_robot_is_refused(tmp_path, slave):
    s = slave(build_fmu("SwarmController", tmp_path, {"robots": 1}))
    s.fmu.enterInitializationMode()
    with pytest.raises(FMICallException):
        s.fmu.exitInitializationMode()
    assert any("n >= 2" in m for m in s.messages)


def test_an_exception_in_do_step_reaches_the_logger(slave):
    s = slave("MasterArm").init()
    s.set(u_l=1e308, F_l=1e308)
    with pytest.raises(FMICallException) as err:
        s.step(0.01)
    assert err.value.status == 2  # fmi2Discard
    # numpy path: math.sin(inf) raises ValueError; compiled path: the state is checked and found non-finite
    assert any(m.startswith(("inst: doStep at t=0: ValueError", "inst: doStep at t=0: FloatingPointError: non-finite"))
               for m in s.messages), s.messages


@pytest.mark.parametrize("interrupt", [KeyboardInterrupt, SystemExit])
def test_an_interrupt_inside_do_step_is_said_and_refuses_the_step(slave, monkeypatch, interrupt):
    """A KeyboardInterrupt or SystemExit raised inside doStep (the host's Ctrl-C, a model calling sys.exit)
    became Fatal with no line, through pythonfmu's double release; now one line, the step refused, and the
    instance can still be freed and another one made."""
    s = slave("DelayLine").init()

    def interrupted(self, t, h):
        raise interrupt()

    for name, module in list(sys.modules.items()):  # the FMU's bundled model (of whichever build is loaded)
        if "hsi_delay_line" in name and hasattr(module, "DelayLine"):
            monkeypatch.setattr(module.DelayLine, "advance", interrupted)
    with pytest.raises(FMICallException) as err:
        s.step(0.01)
    assert err.value.status in (2, 3)  # fmi2Discard (direct path), fmi2Error (pythonfmu's)
    assert any(f"inst: doStep at t=0: interrupted by {interrupt.__name__}" in m for m in s.messages), s.messages
    monkeypatch.undo()
    again = slave("DelayLine", "again").init()
    again.step(0.01)


def test_a_singular_pose_is_reported_not_nan(slave):
    s = slave("MasterController").init()
    s.set(q_l=[0.0, 0.0, -np.pi / 2])
    with pytest.raises(FMICallException):
        s.get("u_l")
    assert any("singular" in m for m in s.messages)


def test_unchanged_sources_are_not_rebuilt(fmu_dir):
    path = build_fmu("DelayLine", fmu_dir)
    before = Path(path).stat().st_mtime_ns
    assert build_fmu("DelayLine", fmu_dir) == path and Path(path).stat().st_mtime_ns == before


def test_a_refused_parameter_leaves_the_shared_interpreter_intact(fmu_dir):
    """pythonfmu 0.7.0 releases the slave class twice after an exception; the FMUs balance it."""
    import gc
    import sys
    import zipfile

    from hsi_cosim.engine.fmu import open_instance
    from hsi_cosim.errors import SimulationError

    path = str(build_fmu("DelayLine", fmu_dir))

    def refused_cycle() -> None:
        inst = open_instance("d", path)
        inst.bind([], [])
        inst.instantiate(0.0, None)
        inst.set_start_values({"T": -1.0})
        inst.enter_initialization()
        with pytest.raises(SimulationError, match="must be >= 0"):
            inst.exit_initialization()
        inst.close()

    refused_cycle()  # imports the FMU's module into this process, under its private name
    with zipfile.ZipFile(path) as zf:
        module = zf.read("resources/slavemodule.txt").decode()
    cls = sys.modules[module].DelayLine
    gc.collect()
    before = sys.getrefcount(cls)
    for _ in range(3):
        refused_cycle()
    gc.collect()
    assert sys.getrefcount(cls) >= before


def test_a_three_dimensional_swarm(tmp_path, slave):
    """r = 3: the plant against the model library, and the controller on the same robots."""
    n, r = 5, 3
    plant = slave(build_fmu("SwarmPlant", tmp_path, {"robots": n, "dims": r}))
    q0 = np.arange(n * r, dtype=float) * 3.0
    plant.init(q_r_0=q0, m=[1.0, 2.0, 3.0, 4.0, 5.0])
    u = np.linspace(-1, 1, n * r)
    plant.set(u_r=u)
    plant.step(0.05)
    q, dq = swarm.ZohSwarm(np.arange(1.0, 6.0), np.ones(n), r).step(q0, np.zeros(n * r), u, 0.05)
    assert np.allclose(plant.get("q_r"), q) and np.allclose(plant.get("dq_r"), dq)
    ctrl = slave(build_fmu("SwarmController", tmp_path, {"robots": n, "dims": r, "obstacles": 1}))
    ctrl.init(tasks="mean_x mean_z variance")
    ctrl.set(q_r=q0, dq_r=0.1, X_l_delayed=[2.0, 1.0, 5.0])
    assert np.allclose(ctrl.get("X_r")[:2], [q0[0::3].mean(), q0[2::3].mean()])
    assert np.all(np.isfinite(ctrl.get("u_r")))


def test_the_fmu_state_is_what_the_model_declares():
    """The state holds every variable, the life cycle and the model's STATE; pythonfmu's own attributes and the
    model's NOT_STATE are left out, and an attribute declared in neither fails getFMUstate, naming it."""
    from components.fmus.hsi_delay_line import DelayLine

    line = DelayLine(instance_name="d", resources=None, visible=False, logger=None)
    line.setup_experiment(0.0)
    line.enter_initialization_mode()
    line.exit_initialization_mode()
    state = line._get_fmu_state()
    assert {"buffer", "T", "width", "time", "_store"} <= set(state) and "modelName" not in state
    line.cache = [1.0]  # made after instantiation, declared nowhere
    with pytest.raises(TypeError, match=r"DelayLine: attributes \['cache'\] are neither in STATE nor in NOT_STATE"):
        line._get_fmu_state()


@pytest.mark.parametrize("fmu_type", ["DelayLine", "NetworkChannel"])
def test_a_channels_initial_output_is_its_input_for_a_host_reading_after_initialization(fmu_dir, fmu_type):
    """FMPy's simulate_fmu sets u before Initialization Mode ends and reads y only after: y(t0) = u(t0)."""
    from fmpy import simulate_fmu

    path = build_fmu(fmu_type, fmu_dir)
    u = {f"u[{i}]": float(i) for i in range(1, 7)}
    r = simulate_fmu(str(path), start_values={**u, "T": 0.05}, stop_time=0.03, output_interval=0.01,
                     output=[f"y[{i}]" for i in range(1, 7)])
    assert [float(r[f"y[{i}]"][0]) for i in range(1, 7)] == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]
    assert [float(r[f"y[{i}]"][-1]) for i in range(1, 7)] == [1.0, 2.0, 3.0, 4.0, 5.0, 6.0]  # the history before t0


def test_a_large_swarms_model_description_grows_linearly():
    """FMI 2.0 lists dependencies per scalar: every output of the swarm controller depends on all its inputs
    (the dependencies attribute left out: FMI's "every known"), the plant's start on its own element."""
    from fmu_build.build import _slave_class

    for fmu_type, structure in (("SwarmController", {"robots": 1024, "dims": 2, "obstacles": 3}),
                                ("SwarmPlant", {"robots": 1024, "dims": 2})):
        small = _slave_class(fmu_type).description_size({**structure, "robots": 128})[1]
        large = _slave_class(fmu_type).description_size(structure)[1]
        assert large <= 8 * small * 1.01, (fmu_type, small, large)  # 8 times the robots, 8 times the entries
