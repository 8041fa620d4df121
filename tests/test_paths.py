"""The same answers on every path (docs/fmus.md, "Direct access"): one sequence of FMI calls through the
loader's direct access, through pythonfmu's path (HSI_COSIM_DIRECT=0) and out of process
(HSI_COSIM_OUT_OF_PROCESS=1), FMI 2.0 and 3.0, and what the host sees of each call (its status, its values, the
lines logged meanwhile) compared call by call.

The divergences chosen, both of FMI 2.0's status queries: lastSuccessfulTime before the first step is the start
time on the direct path, NaN on pythonfmu's (the standard asks for the end of the last successful step; before
any, the start); and after fmi2Reset, fmi2Terminated is false on the direct path, where pythonfmu keeps the
true of a step that failed before the reset (a reset starts the instance afresh).
"""
from __future__ import annotations

import math

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from test_direct import _count_calls, _python_slave

from conftest import Slave
from fmu_build import build_fmu

START = 0.5


def _normal(value: object) -> object:
    """A value as compared: NaN equal to NaN, an FMU state's handle not compared."""
    if isinstance(value, float) and math.isnan(value):
        return "nan"
    if isinstance(value, list | tuple):
        return [_normal(v) for v in value]
    if hasattr(value, "value") and type(value).__name__ == "c_void_p":
        return "state"
    return value


class Transcript:
    """Each call's (name, status, value, log lines since the call before)."""

    def __init__(self, s: Slave) -> None:
        self.s, self.calls = s, []

    def __call__(self, name: str, fn, *args):
        seen = len(self.s.messages)
        try:
            value, status = fn(*args), 0
        except FMICallException as exc:
            value, status = None, exc.status
        self.calls.append((name, status, _normal(value), tuple(self.s.messages[seen:])))
        return value


def _run(s: Slave, inputs: str, outputs: str, width: int, bad: list[float]) -> list[tuple]:
    f, fmi3 = s.fmu, s.fmi3
    ins = [s.vr[f"{inputs}[1]"]] if fmi3 else [s.vr[f"{inputs}[{k}]"] for k in range(1, width + 1)]
    outs = [s.vr[f"{outputs}[1]"]] if fmi3 else [s.vr[f"{outputs}[{k}]"] for k in range(1, 4)]
    put = (lambda v: f.setFloat64(ins, v)) if fmi3 else (lambda v: f.setReal(ins, v))
    take = (lambda: f.getFloat64(outs, 3)) if fmi3 else (lambda: f.getReal(outs))
    log = Transcript(s)
    for run in range(2):  # the second after a reset
        if fmi3:
            log("enterInitializationMode", f.enterInitializationMode, None, START, None)
        else:
            log("setupExperiment", f.setupExperiment, None, START, None)
            log("enterInitializationMode", f.enterInitializationMode)
        log("set", put, [0.1 * (k + 1) for k in range(width)])
        log("exitInitializationMode", f.exitInitializationMode)
        log("get", take)
        for k in range(3):
            log("set", put, [0.2 * (k + 1)] * width)
            log("doStep", f.doStep, START + k * 0.01, 0.01)
            log("get", take)
        if not fmi3:
            log("lastSuccessfulTime", f.getRealStatus, 2)
            log("terminated", f.getBooleanStatus, 3)
            log("status", f.getStatus, 0)
        if run == 0:
            state = log("getFMUstate", s.get_state)
            log("doStep", f.doStep, START + 0.03, 0.01)
            log("setFMUstate", s.set_state, state)
            log("get", take)
            log("set bad", put, bad)
            log("doStep bad", f.doStep, START + 0.03, 0.01)
            log("get", take)
            if not fmi3:
                log("terminated after the failed step", f.getBooleanStatus, 3)
                log("lastSuccessfulTime after the failed step", f.getRealStatus, 2)
            log("reset", f.reset)
    log("terminate", f.terminate)
    return log.calls


@pytest.mark.parametrize("fmi_version", [2, 3])
@pytest.mark.parametrize("fmu_type,inputs,outputs,width,bad", [
    ("DelayLine", "u", "y", 6, [1e300] * 6),
    ("MasterArm", "u_l", "q_l", 3, [float("nan")] * 3),  # a doStep that fails: a non-finite arm state
], ids=["DelayLine", "MasterArm"])
def test_the_direct_path_and_pythonfmus_answer_every_call_alike(fmu_dir, monkeypatch, fmi_version, fmu_type, inputs,
                                                                 outputs, width, bad):
    path = build_fmu(fmu_type, fmu_dir, fmi_version=fmi_version)
    seen = {}
    for mode, direct, remote in (("direct", "1", "0"), ("pythonfmu", "0", "0"), ("out of process", "1", "1")):
        monkeypatch.setenv("HSI_COSIM_DIRECT", direct)
        monkeypatch.setenv("HSI_COSIM_OUT_OF_PROCESS", remote)
        s = Slave(path, "paths")
        try:
            seen[mode] = _run(s, inputs, outputs, width, bad)
            assert any("out of process: worker pid" in m for m in s.messages) == (remote == "1")
        finally:
            s.close(terminate=False)
    ours, theirs = seen["direct"], seen["pythonfmu"]
    assert seen["out of process"] == ours  # the worker runs the direct path: the host sees the same, call by call
    assert [c[0] for c in ours] == [c[0] for c in theirs]
    reset = [c[0] for c in ours].index("reset")
    for k, (a, b) in enumerate(zip(ours, theirs)):
        if a[0] == "terminated" and k > reset and fmu_type == "MasterArm":  # the divergences chosen (module
            assert a[1:] == (0, False, ()) and b[1:] == (0, True, ())  # docstring): the reset starts afresh
            continue
        assert a == b, (a, b)
    failed = [c for c in ours if c[0] == "doStep bad"]
    if fmu_type == "MasterArm":
        assert failed[0][1] >= 2 and any("non-finite" in line for line in failed[0][3]), failed  # status, log line
    if fmi_version == 2:
        first = next(c for c in ours if c[0] == "lastSuccessfulTime")
        assert first[2] == pytest.approx(START + 0.03)


def test_the_last_successful_time_before_any_step_is_the_start_time(fmu_dir, monkeypatch):
    """Direct: the start time; pythonfmu's path: NaN (the divergence chosen)."""
    for direct, before in (("1", START), ("0", "nan")):
        monkeypatch.setenv("HSI_COSIM_DIRECT", direct)
        s = Slave(build_fmu("DelayLine", fmu_dir), "start")
        try:
            s.fmu.setupExperiment(startTime=START)
            s.fmu.enterInitializationMode()
            s.fmu.exitInitializationMode()
            assert _normal(s.fmu.getRealStatus(2)) == before
            s.fmu.doStep(START, 0.01)
            assert s.fmu.getRealStatus(2) == pytest.approx(START + 0.01)
        finally:
            s.close()


def test_fmi3_vector_elements_bypass_python(fmu_dir, monkeypatch):
    """FMI 3.0 is served directly too: getFloat64, setFloat64 and doStep of arrays reach no Python method."""
    monkeypatch.setenv("HSI_COSIM_DIRECT", "1")
    s = Slave(build_fmu("MasterArm", fmu_dir, fmi_version=3), "probe3")
    try:
        counts = _count_calls(_python_slave("probe3", "MasterArm"), "set_float64", "get_float64", "do_step")
        s.init()
        s.set(u_l=[0.1, -0.2, 0.05], F_l=[0.0, 0.0, 0.0])
        s.step(0.001)
        q_l = s.get("q_l")
        assert counts == {"set_float64": 0, "get_float64": 0, "do_step": 0} and np.all(np.isfinite(q_l))
    finally:
        s.close()
