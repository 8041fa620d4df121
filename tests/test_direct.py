"""The loader's direct access (fmu_build/native/direct.c, components/fmus/access.py).

The FMU's binary serves getReal/setReal of vector elements and doStep without pythonfmu: the results must be
the very numbers of pythonfmu's path (HSI_COSIM_DIRECT=0), the Python methods must really be bypassed where
they can be and used where they must be, and a reset must hand the new slave over as instantiation does.
"""
from __future__ import annotations

import gc

import numpy as np
import pytest

from hsi_cosim import scenario
from hsi_cosim.studies.run import simulate
from tests.helpers import ROOT


def _python_slave(instance_name: str, type_name: str):
    """The FMU's Python slave object in this process (pythonfmu made it in the shared interpreter)."""
    found = [o for o in gc.get_objects() if type(o).__name__ == type_name
             and getattr(o, "instance_name", None) == instance_name]
    assert len(found) == 1, found
    return found[0]


def _count_calls(obj, *names: str) -> dict[str, int]:
    """Count the calls of the slave's methods that pythonfmu makes by name (an instance attribute wins)."""
    counts = dict.fromkeys(names, 0)
    for name in names:
        method = getattr(obj, name)

        def counted(*args, _method=method, _name=name):
            counts[_name] += 1
            return _method(*args)

        setattr(obj, name, counted)
    return counts


@pytest.mark.parametrize("direct", ["1", "0"])
def test_vector_elements_bypass_python_and_scalars_do_not(slave, monkeypatch, direct):
    monkeypatch.setenv("HSI_COSIM_DIRECT", direct)
    s = slave("MasterArm", name=f"probe{direct}")
    counts = _count_calls(_python_slave(f"probe{direct}", "MasterArm"), "set_real", "get_real", "do_step")
    s.init()
    s.set(u_l=[0.1, -0.2, 0.05], F_l=[0.0, 0.0, 0.0])
    s.step(0.001)
    q_l = s.get("q_l")
    bypassed = {"set_real": 0, "get_real": 0, "do_step": 0}
    served = {"set_real": 2, "get_real": 1, "do_step": 1}
    assert counts == (bypassed if direct == "1" else served)
    l1 = s.get("l1")  # a scalar parameter: pythonfmu's path in both
    assert counts["get_real"] == (1 if direct == "1" else 2)
    mixed = s.fmu.getReal([s.vr["q_l[2]"], s.vr["l1"]])  # a list with a scalar: pythonfmu's, the same values
    assert mixed == [q_l[1], l1[0]] and counts["get_real"] == (2 if direct == "1" else 3)
    assert np.all(np.isfinite(q_l)) and not np.allclose(q_l, s.get("q_l") * 0.0)


def test_the_direct_path_gives_pythonfmus_numbers_bit_for_bit(monkeypatch, fmu_dir):
    """The paper's loop for 3 s at 5 ms, FMI 2.0 and 3.0, with and without direct access."""
    for fmi_version in (2, 3):
        runs = {}
        for direct in ("1", "0"):
            monkeypatch.setenv("HSI_COSIM_DIRECT", direct)
            sc = scenario.load(ROOT / "scenarios" / "paper_5ms.json",
                               {"experiment.stop_time": 3.0, "experiment.output_interval": 0.005,
                                "fmi_version": fmi_version}, fmu_dir)
            run = simulate(sc)
            runs[direct] = (run.columns, run.values)
        assert runs["1"][0] == runs["0"][0] and runs["1"][1].shape == runs["0"][1].shape
        assert runs["1"][1].shape[0] == 601
        assert np.array_equal(runs["1"][1], runs["0"][1], equal_nan=False), fmi_version


def _three_steps(s) -> np.ndarray:
    """q_l after each of three steps of 1 ms with a fixed torque."""
    q_l = []
    for _ in range(3):
        s.set(u_l=[0.1, -0.2, 0.05])
        s.step(0.001)
        q_l.append(s.get("q_l"))
    return np.array(q_l)


def test_a_reset_instance_is_served_directly_from_its_start(slave):
    s = slave("MasterArm", name="reset_probe")
    s.init()
    first = _three_steps(s)
    s.fmu.reset()
    s.fmu.setupExperiment(startTime=0.0)
    s.t = 0.0
    gc.collect()  # the slave before the reset is gone
    counts = _count_calls(_python_slave("reset_probe", "MasterArm"), "set_real", "get_real", "do_step")
    s.init()
    again = _three_steps(s)
    assert counts == {"set_real": 0, "get_real": 0, "do_step": 0}
    assert np.array_equal(first, again)


def test_any_number_of_lists_is_planned_once_and_served_from_the_cache(slave):
    """The loader keeps every valueReference list it has planned (a hash table per direction): 64 lists of a
    DelayLine's outputs in 64 orders are each planned once, and served again without the slave."""
    from itertools import islice, permutations

    s = slave("DelayLine", name="lists")
    s.init(T=0.0)
    s.set(u=[1.0, 2.0, 3.0, 4.0, 5.0, 6.0])
    s.step(0.001)
    y = s.get("y").tolist()
    counts = _count_calls(_python_slave("lists", "DelayLine"), "_real_plan")
    refs = [s.vr[f"y[{k}]"] for k in range(1, 7)]
    orders = list(islice(permutations(range(6)), 64))
    for _ in range(3):
        for order in orders:
            assert s.fmu.getReal([refs[k] for k in order]) == [y[k] for k in order]
    assert counts["_real_plan"] == 63  # each planned at its first sight only (the first order was, by get)


@pytest.mark.parametrize("direct", ["1", "0"])
def test_a_set_makes_outputs_stale_by_the_plans_table_in_each_phase(any_slave, monkeypatch, direct):
    """A DelayLine's y depends on u in Initialization Mode only (y(0) = u(0)), not while running: a set of u
    is seen by the next get in the first phase and not in the second, whoever serves the set."""
    monkeypatch.setenv("HSI_COSIM_DIRECT", direct)
    s = any_slave("DelayLine", name=f"stale{direct}")
    s.set(T=0.01)
    if s.fmi3:
        s.fmu.enterInitializationMode(startTime=0.0)
    else:
        s.fmu.enterInitializationMode()
    s.set(u=1.0)
    assert s.get("y").tolist() == [1.0] * 6
    s.set(u=2.0)
    assert s.get("y").tolist() == [2.0] * 6  # initializing: stale_if[1]
    s.fmu.exitInitializationMode()
    s.set(u=3.0)
    assert s.get("y").tolist() == [2.0] * 6  # running: stale_if[0] is 0, y is still u(0)
    s.step(0.005)
    assert s.get("y").tolist() == [2.0] * 6  # u(t - T) for t < T
    plan = _python_slave(f"stale{direct}", "DelayLine")._plans
    assert {p.stale_if for p in plan.values() if p.runs[0][0] == "u"} == {b"\x00\x01"}
