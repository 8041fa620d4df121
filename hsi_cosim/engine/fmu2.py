"""An FMI 2.0 co-simulation instance, driven through fmpy.fmi2.FMU2Slave.

Value references are resolved once; each batched getReal/setReal reuses preallocated
ctypes buffers and arguments, and the per-step calls go straight to the library's
functions (fmu_base.raw_function), without FMPy's Python wrapper.
"""
from __future__ import annotations

import ctypes
from dataclasses import dataclass, field
from typing import Any

import numpy as np
from fmpy import calloc, free
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Integer,
    fmi2Real,
    fmi2ValueReference,
)

from hsi_cosim.engine.fmu_base import FmuBase, raw_function


@dataclass(frozen=True)
class ValueBuffers:
    """Preallocated ctypes arrays for one batched fmi2GetReal or fmi2SetReal, and a numpy view of the values."""

    value_references: ctypes.Array
    values: ctypes.Array
    view: np.ndarray
    size: int
    c_size: ctypes.c_size_t = field(init=False, repr=False)  # size, as the raw call takes it

    def __post_init__(self) -> None:
        object.__setattr__(self, "c_size", ctypes.c_size_t(self.size))

    @classmethod
    def of(cls, vrs: list[int], over: np.ndarray | None = None, **more: Any) -> ValueBuffers:
        """Buffers for the list ``vrs``; with ``over`` (contiguous float64 of its size), the values are its
        memory, so that what the caller computes there is sent without a copy."""
        n = len(vrs)
        if not n:
            return cls((fmi2ValueReference * 0)(), (fmi2Real * 0)(), np.zeros(0), 0, **more)
        values = (fmi2Real * n)() if over is None else (fmi2Real * n).from_buffer(over)
        return cls((fmi2ValueReference * n)(*vrs), values, np.frombuffer(values, dtype=np.float64), n, **more)


@dataclass(frozen=True)
class RateBuffers(ValueBuffers):
    """ValueBuffers for one fmi2SetRealInputDerivatives or fmi2GetRealOutputDerivatives: the values are
    derivatives of the order in ``orders``."""

    orders: ctypes.Array | None = None


class Fmu2Instance(FmuBase):
    """An instantiated FMI 2.0 co-simulation FMU."""

    def __init__(self, name: str, path: str, unzip_dir: str) -> None:
        super().__init__(name, path)
        md = self.interface.model_description
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(lambda env, inst, status, cat, msg: self._message(status, msg))
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip_dir,
                               modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self._in = self._out = ValueBuffers.of([])
        self._out_rates = RateBuffers.of([])
        self._rates = np.zeros(0)  # get_output_rates' answer: every bound output's, 0 for a discrete one
        self._rated: np.ndarray | None = None  # the bound outputs' positions that have derivatives (None: all)

    def instantiate(self, start_time: float, stop_time: float | None) -> None:
        self.call("fmi2Instantiate", self.slave.instantiate, False, self._callbacks, True)
        self._instantiated = True
        dll, self._component = self.slave.dll, ctypes.c_void_p(self.slave.component)
        self._set_real, self._get_real, self._set_rates, self._get_rates = (raw_function(dll, f) for f in (
            "fmi2SetReal", "fmi2GetReal", "fmi2SetRealInputDerivatives", "fmi2GetRealOutputDerivatives"))
        self._do_step = dll.fmi2DoStep  # FMPy's prototype converts the two floats
        self.time = start_time
        self.call("fmi2SetupExperiment", self.slave.setupExperiment, None, start_time, stop_time)

    def set_start_values(self, values: dict[str, float | str]) -> None:
        """Set parameters and start values by scalar variable name."""
        by_type: dict[str, list[tuple[int, object]]] = {"Real": [], "String": [], "Integer": [], "Boolean": []}
        for k, v in values.items():
            info = self.vars[k]
            cast = {"Real": float, "String": str, "Integer": int, "Boolean": bool}[info.type]
            by_type[info.type].append((info.valueReference, cast(v)))
        for kind, pairs in by_type.items():
            if pairs:
                self.call(f"fmi2Set{kind}", getattr(self.slave, f"set{kind}"), [r for r, _ in pairs],
                          [v for _, v in pairs])

    def enter_initialization(self) -> None:
        self.call("fmi2EnterInitializationMode", self.slave.enterInitializationMode)

    def exit_initialization(self) -> None:
        self.call("fmi2ExitInitializationMode", self.slave.exitInitializationMode)

    def _free(self) -> None:
        self.slave.fmi2FreeInstance(self.slave.component)

    def buffers(self, names: list[str], over: np.ndarray | None = None) -> ValueBuffers:
        """Preallocated buffers for some Real variables (see set_inputs; ``over``: see ValueBuffers.of)."""
        return ValueBuffers.of([self.vars[n].valueReference for n in names], over)

    def send(self, buf: ValueBuffers) -> None:
        """One batched fmi2SetReal of the values already in ``buf`` (see buffers)."""
        if buf.size:
            status = self._set_real(self._component, buf.value_references, buf.c_size, buf.values)
            if status > 1:  # checked here, not in a call per step: the hot path stays a ctypes call
                self.check("fmi2SetReal", status)

    @property
    def interpolates(self) -> bool:
        """Whether the FMU takes input derivatives (canInterpolateInputs)."""
        return bool(self.interface.model_description.coSimulation.canInterpolateInputs)

    def rate_buffers(self, names: list[str], order: int, over: np.ndarray | None = None) -> RateBuffers:
        """Preallocated buffers for the derivatives of one order of some Real variables (see send_rates;
        ``over``: see ValueBuffers.of)."""
        return RateBuffers.of([self.vars[v].valueReference for v in names], over,
                              orders=(fmi2Integer * len(names))(*[order] * len(names)))

    def send_rates(self, buf: RateBuffers) -> None:
        """One fmi2SetRealInputDerivatives of the derivatives already in ``buf``."""
        if buf.size:
            status = self._set_rates(self._component, buf.value_references, buf.c_size, buf.orders, buf.values)
            if status > 1:
                self.check("fmi2SetRealInputDerivatives", status)

    @property
    def output_derivative_order(self) -> int:
        return int(self.interface.model_description.coSimulation.maxOutputDerivativeOrder or 0)

    def bind(self, inputs: list[str], outputs: list[str]) -> None:
        super().bind(inputs, outputs)
        if self.output_derivative_order:  # FMI 2.0 defines them for continuous Real outputs only
            rated = [i for i, o in enumerate(outputs) if self.vars[o].variability == "continuous"]
            self._rates = np.zeros(len(outputs))
            every = len(rated) == len(outputs)  # then the call writes the answer itself
            self._rated = None if every else np.array(rated, dtype=np.intp)
            self._out_rates = self.rate_buffers([outputs[i] for i in rated], 1, self._rates if every else None)

    def get_output_rates(self) -> np.ndarray:
        buf = self._out_rates
        if buf.size:
            status = self._get_rates(self._component, buf.value_references, buf.c_size, buf.orders, buf.values)
            if status > 1:
                self.check("fmi2GetRealOutputDerivatives", status)
            if self._rated is not None:
                self._rates[self._rated] = buf.view
        return self._rates

    def get_outputs(self) -> np.ndarray:
        """One batched fmi2GetReal of the bound outputs (a view, valid until the next call)."""
        buf = self._out
        if buf.size:
            status = self._get_real(self._component, buf.value_references, buf.c_size, buf.values)
            if status > 1:
                self.check("fmi2GetReal", status)
        return buf.view

    def do_step(self, t: float, h: float) -> None:
        status = self._do_step(self._component, t, h, 1)
        if status > 1:
            self.time = t
            self.check(f"fmi2DoStep({t:.6g}, {h:.6g})", status)
        self.time = t + h
