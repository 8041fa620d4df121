"""An FMI 3.0 co-simulation instance, driven through fmpy.fmi3.FMU3Slave, with the scalar names of FMI 2.0.

An array variable is set and read whole: the instance keeps the last value of every
element of its Real inputs (from the start values on), so a buffer that sets some
elements of an array sends the others unchanged.
"""
from __future__ import annotations

import ctypes
from dataclasses import dataclass, field

import numpy as np
from fmpy.fmi2 import fmi2Real, fmi2ValueReference

from hsi_cosim.engine.fmu2 import ValueBuffers
from hsi_cosim.engine.fmu_base import FmuBase, raw_function
from hsi_cosim.engine.interface import VariableInfo
from hsi_cosim.engine.signals import split_element


@dataclass(frozen=True)
class ValueBuffers3(ValueBuffers):
    """Buffers for one batched fmi3GetFloat64 or fmi3SetFloat64 of whole array variables.

    value_references: the arrays (in the order their elements come); values: all their elements; view: the
    elements asked for, which is a view of values where they are exactly all of them in order (then positions
    is None) and a copy otherwise, with their positions in values. count: the number of valueReferences.
    full: values as numpy; inputs: for a buffer of inputs, where its values lie in the instance's record of
    the inputs last set (None for outputs).
    """

    positions: np.ndarray | None = None
    count: int = 0
    full: np.ndarray | None = None
    inputs: np.ndarray | None = None
    c_count: ctypes.c_size_t = field(init=False, repr=False)

    def __post_init__(self) -> None:
        super().__post_init__()
        object.__setattr__(self, "c_count", ctypes.c_size_t(self.count))


class Fmu3Instance(FmuBase):
    """An instantiated FMI 3.0 co-simulation FMU with the interface of the FMI 2.0 instance (scalar names)."""

    def __init__(self, name: str, path: str, unzip_dir: str) -> None:
        from fmpy.fmi3 import FMU3Slave, fmi3Boolean, fmi3Float64

        super().__init__(name, path)
        md = self.interface.model_description
        self.slave = FMU3Slave(guid=md.guid, unzipDirectory=unzip_dir,
                               modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self._experiment: tuple[float, float | None] = (0.0, None)
        # the last value set of every element of the Real inputs: one record, a view of it per array
        inputs = [v for v in self.vars.values() if v.causality == "input" and v.type == "Real"]
        self._input_record = np.array([float(v.start or 0.0) for v in inputs])
        self._input_at = {(v.valueReference, max(v.offset, 0)): i for i, v in enumerate(inputs)}
        self._inputs: dict[int, np.ndarray] = {}
        for i, v in enumerate(inputs):
            if v.offset <= 0:  # arrays' elements come in order (see interface._scalars)
                self._inputs[v.valueReference] = self._input_record[i:i + v.size]
        self._flags = [fmi3Boolean() for _ in range(3)]
        self._last_time = fmi3Float64()
        self._in = self._out = self.buffers([])

    def _log(self, env, status, category, message) -> None:  # the ctypes callback FMPy wraps
        self._message(status, message)

    def instantiate(self, start_time: float, stop_time: float | None) -> None:
        self.call("fmi3InstantiateCoSimulation", self.slave.instantiate, False, True, False, False, self._log)
        self._instantiated = True
        dll, self._component = self.slave.dll, ctypes.c_void_p(self.slave.component)
        self._set_real, self._get_real = (raw_function(dll, f) for f in ("fmi3SetFloat64", "fmi3GetFloat64"))
        self._do_step = dll.fmi3DoStep  # FMPy's prototype converts the two floats
        self._step_results = (*map(ctypes.byref, self._flags), ctypes.byref(self._last_time))
        self.time = start_time
        self._experiment = (start_time, stop_time)  # FMI 3.0 takes them at fmi3EnterInitializationMode

    def set_start_values(self, values: dict[str, float | str]) -> None:
        """Set parameters and start values by scalar variable name (an array's other elements kept)."""
        arrays: dict[int, np.ndarray] = {}
        others: dict[str, list[tuple[int, object]]] = {}
        for k, value in values.items():
            v = self.vars[k]
            if v.type == "Real":
                if v.valueReference not in arrays:
                    current = self._inputs.get(v.valueReference)
                    arrays[v.valueReference] = current if current is not None else np.array(
                        [float(self.vars[e].start or 0.0) for e in self._elements(v)])
                arrays[v.valueReference][max(v.offset, 0)] = float(value)
            else:  # a scalar String, Boolean or integer of its declared FMI 3.0 type (Int32, UInt8, ...)
                cast = str if v.type == "String" else bool if v.type == "Boolean" else int
                others.setdefault(v.fmi_type, []).append((v.valueReference, cast(value)))
        if arrays:
            self.call("fmi3SetFloat64", self.slave.setFloat64, list(arrays),
                      [x for a in arrays.values() for x in a.tolist()])
        for fmi_type, pairs in others.items():
            setter = getattr(self.slave, f"set{fmi_type}", None)
            if setter is None:
                raise self.failure(f"fmi3Set{fmi_type}", ValueError(f"FMPy cannot set {fmi_type} variables"))
            self.call(f"fmi3Set{fmi_type}", setter, [r for r, _ in pairs], [v for _, v in pairs])

    def _elements(self, v: VariableInfo) -> list[str]:
        if v.offset < 0:
            return [v.name]
        return self.interface.vectors[split_element(v.name)[0]]

    def enter_initialization(self) -> None:
        t0, t1 = self._experiment
        self.call("fmi3EnterInitializationMode", self.slave.enterInitializationMode, None, t0, t1)

    def exit_initialization(self) -> None:
        self.call("fmi3ExitInitializationMode", self.slave.exitInitializationMode)

    def _free(self) -> None:
        self.slave.fmi3FreeInstance(self.slave.component)

    def buffers(self, names: list[str]) -> ValueBuffers3:
        """Buffers for some Real scalars: whole arrays go to and from the FMU (see the module)."""
        size = {self.vars[n].valueReference: self.vars[n].size for n in names}  # of each array, in order
        refs = list(size)
        starts = dict(zip(refs, np.cumsum([0] + list(size.values())).tolist()))
        total = sum(size.values())
        positions = np.array([starts[self.vars[n].valueReference] + max(self.vars[n].offset, 0) for n in names],
                             dtype=np.intp)
        values = (fmi2Real * total)()
        full = np.frombuffer(values, dtype=np.float64) if total else np.zeros(0)
        whole = len(names) == total and bool(np.all(positions == np.arange(total)))
        view = full if whole else np.zeros(len(names))
        at = [self._input_at.get((vr, k)) for vr in refs for k in range(size[vr])]
        inputs = None if None in at else np.array(at, dtype=np.intp)
        return ValueBuffers3((fmi2ValueReference * len(refs))(*refs), values, view, total,
                             None if whole else positions, len(refs), full, inputs)

    def send(self, buf: ValueBuffers3) -> None:
        if not buf.size:
            return
        if buf.positions is not None:  # complete the arrays from the values last set
            buf.full[:] = self._input_record[buf.inputs]
            buf.full[buf.positions] = buf.view
        self._input_record[buf.inputs] = buf.full
        status = self._set_real(self._component, buf.value_references, buf.c_count, buf.values, buf.c_size)
        if status > 1:  # checked here, not in a call per step: the hot path stays a ctypes call
            self.check("fmi3SetFloat64", status)

    def get_outputs(self) -> np.ndarray:
        buf = self._out
        if buf.size:
            status = self._get_real(self._component, buf.value_references, buf.c_count, buf.values, buf.c_size)
            if status > 1:
                self.check("fmi3GetFloat64", status)
            if buf.positions is not None:
                buf.full.take(buf.positions, out=buf.view)
        return buf.view

    def do_step(self, t: float, h: float) -> None:
        status = self._do_step(self._component, t, h, True, *self._step_results)
        if status > 1:
            self.time = t
            self.check(f"fmi3DoStep({t:.6g}, {h:.6g})", status)
        self.time = t + h
