"""FMI 3.0 builds of the blocks: the same declarations as FMI 2.0, vectors as array variables.

Each type's behaviour through fmpy.fmi3 against the model library and its state handling are the
``any_slave`` tests of test_fmus.py; here: validation, the interface against the FMI 2.0 build, the
master driving FMI 3.0 (alone and mixed with FMI 2.0), and Ecos.
"""
import json
import subprocess
import sys

import numpy as np
import pytest
from fmpy import read_model_description
from fmpy.validation import validate_fmu

from fmu_build import FMU_TYPES, build_fmu
from helpers import PAPER, SCENARIOS, third_party_leftovers
from hsi_cosim import scenario
from hsi_cosim.engine.fmu import interface
from hsi_cosim.studies.run import simulate


@pytest.fixture(scope="module")
def fmus3(fmu_dir):
    return {t: build_fmu(t, fmu_dir, fmi_version=3) for t in FMU_TYPES}


@pytest.mark.parametrize("fmu_type", FMU_TYPES)
def test_fmpy_validates_the_fmi3_build_and_its_interface_is_the_fmi2_one(fmu_dir, fmus3, fmu_type):
    path3 = fmus3[fmu_type]
    assert validate_fmu(str(path3)) == []
    md = read_model_description(str(path3))
    assert md.fmiVersion == "3.0" and md.coSimulation.canGetAndSetFMUstate and md.coSimulation.canSerializeFMUstate
    a, b = interface(path3), interface(build_fmu(fmu_type, fmu_dir))
    assert list(a.variables) == ["time"] + list(b.variables)  # the independent variable FMI 3.0 requires
    for name, v in b.variables.items():
        w = a.variables[name]
        assert (w.type, w.causality, w.variability, w.unit, w.min) == (v.type, v.causality, v.variability,
                                                                        v.unit, v.min), name
        if v.start is not None:
            assert float(w.start) == float(v.start) if v.type != "String" else w.start == v.start
    assert a.dependencies == b.dependencies and a.initial_dependencies == b.initial_dependencies


def test_a_vector_is_one_array_variable(fmus3):
    md = read_model_description(str(fmus3["SwarmController"]))
    q_r = next(v for v in md.modelVariables if v.name == "q_r")
    assert (q_r.type, q_r.causality, q_r.unit, [d.start for d in q_r.dimensions]) == ("Float64", "input", "m", [16])
    assert not any(v.name.startswith("q_r[") for v in md.modelVariables)
    u_r = next(o for o in md.outputs if o.variable.name == "u_r")
    assert u_r.dependencies is None  # FMI: every input, as u_r depends on q_r, dq_r, X_l_delayed, dX_l_delayed
    assert [d.name for d in next(o for o in md.outputs if o.variable.name == "X_r").dependencies] == ["q_r"]


def run_paper(fmu_dir, stop, **versions):
    raw = json.loads(PAPER.read_text())
    raw["experiment"]["stop_time"] = stop
    for inst, version in versions.items():
        if inst == "all":
            raw["fmi_version"] = version
        else:
            raw["instances"][inst]["fmi_version"] = version
    sc = scenario.from_dict(raw, "paper", SCENARIOS, None, fmu_dir)
    return sc, simulate(sc)


def test_the_paper_run_with_fmi3_fmus_equals_the_fmi2_run(fmu_dir):
    sc2, r2 = run_paper(fmu_dir, 10.0)
    sc3, r3 = run_paper(fmu_dir, 10.0, all=3)
    assert all(s.path.endswith("_fmi3.fmu") for s in sc3.instances)
    assert not any(s.path.endswith("_fmi3.fmu") for s in sc2.instances)
    assert r2.columns == r3.columns and np.array_equal(r2.values, r3.values)  # bit for bit
    _, mixed = run_paper(fmu_dir, 10.0, swarm_ctrl=3, delay_l2r=3, human=3)  # FMI 2.0 and 3.0 side by side
    assert np.array_equal(mixed.values, r2.values)


def test_the_cli_builds_fmi3(fmu_dir, tmp_path):
    out = subprocess.run([sys.executable, "-m", "hsi_cosim.cli", "build", str(PAPER),
                          "--fmi-version", "3", "--out", str(tmp_path)], capture_output=True, text=True)
    assert out.returncode == 0, out.stderr
    built = out.stdout.split()
    assert len(built) == 6 and all(p.endswith("_fmi3.fmu") for p in built)


def test_ecos_loads_fmi3_fmus_but_not_their_array_variables(fmu_dir, tmp_path):
    """Ecos 0.7.2 reads every FMI 3.0 variable as a scalar (src/fmilibcpp/fmi3/fmi3_model_description.cpp):
    an SSP that connects array elements is refused by name; a scalar parameter of an FMI 3.0 FMU is set."""
    from test_interop import ecos

    from hsi_cosim.scenario import ssp_write

    with third_party_leftovers("ecos_ssp_*"):
        EcosSimulation = ecos()
        overrides = {"experiment.algorithm": "jacobi", "experiment.stop_time": 1.0, "fmi_version": 3}
        sc = scenario.load(PAPER, overrides, fmu_dir)
        archive = ssp_write.export(sc, tmp_path / "paper3.ssp")
        with pytest.raises(Exception, match=r"No such real property: \w+::\w+\[1\]"):
            EcosSimulation(step_size=0.005, ssp_path=str(archive))
        raw = {"name": "delay3", "fmi_version": 3,
               "instances": {"delay": {"fmu": "DelayLine", "parameters": {"T": 0.3}}},
               "connections": [], "experiment": {"stop_time": 1.0, "step": 0.005, "algorithm": "jacobi"}}
        one = ssp_write.export(scenario.from_dict(raw, "delay3", tmp_path, None, fmu_dir), tmp_path / "delay3.ssp")
        sim = EcosSimulation(step_size=0.005, ssp_path=str(one))
        sim.init(parameter_set=ssp_write.PARAMETER_SET)
        assert sim.get_real("delay::T") == 0.3
        for _ in range(10):
            sim.step()
        sim.terminate()
        sim.free()


def test_the_master_sets_some_elements_of_an_array_and_keeps_the_others(fmus3):
    """FMI 3.0 sets an array whole: elements not in a buffer keep the value last set (the start values first)."""
    from hsi_cosim.engine.fmu import Fmu3Instance, open_instance

    inst = open_instance("delay", str(fmus3["DelayLine"]))
    assert isinstance(inst, Fmu3Instance)
    try:
        inst.bind([], ["y[6]", "y[1]", "y[3]"])
        inst.instantiate(0.0, 1.0)
        inst.set_start_values({"T": 0.0, "u[2]": 7.0})
        inst.enter_initialization()
        inst.exit_initialization()
        some = inst.buffers(["u[5]", "u[1]"])
        inst.set_inputs(np.array([5.0, 1.0]), some)
        inst.do_step(0.0, 0.01)
        assert inst.get_outputs().tolist() == [0.0, 1.0, 0.0]
        inst.set_inputs(np.array([6.0, 3.0]), inst.buffers(["u[6]", "u[3]"]))
        inst.do_step(0.01, 0.01)
        assert inst.get_outputs().tolist() == [6.0, 1.0, 3.0]  # u[1] kept from the first buffer
        assert inst._inputs[inst.vars["u[1]"].valueReference].tolist() == [1.0, 7.0, 3.0, 0.0, 5.0, 6.0]
    finally:
        inst.close()
