"""FMU files and instances: an FMU's declared interface, and one instance driven through FMPy.

:func:`interface` reads a modelDescription once per file version. An
:class:`FmuInstance` drives fmpy.fmi2.FMU2Slave, an :class:`Fmu3Instance`
fmpy.fmi3.FMU3Slave. Value references are resolved once; each batched
getReal/setReal (getFloat64/setFloat64) reuses preallocated ctypes buffers. Log
messages of the FMU are collected per instance so that a failure can be
reported with the FMU's own words.

The rest of hsi-cosim sees scalar variables only, whatever the FMI version: an
FMI 3.0 array variable ``q_r`` of dimension 16 is the scalars ``q_r[1]`` ..
``q_r[16]`` (the names FMI 2.0 gives them), each knowing its array's
valueReference and its position in it.
"""
from __future__ import annotations

import atexit
import ctypes
import shutil
import zipfile
from dataclasses import dataclass
from functools import cache
from pathlib import Path, PurePosixPath

import numpy as np
from fmpy import calloc, extract, free, read_model_description
from fmpy.fmi1 import FMICallException
from fmpy.fmi2 import (
    FMU2Slave,
    fmi2CallbackAllocateMemoryTYPE,
    fmi2CallbackFreeMemoryTYPE,
    fmi2CallbackFunctions,
    fmi2CallbackLoggerTYPE,
    fmi2Real,
    fmi2ValueReference,
)
from fmpy.model_description import ModelDescription

from hsi_cosim.engine.signals import split_element
from hsi_cosim.errors import SimulationError

STATUS = {0: "ok", 1: "warning", 2: "discard", 3: "error", 4: "fatal", 5: "pending"}


@dataclass(frozen=True)
class VariableInfo:
    """A scalar variable of an FMU."""

    name: str
    valueReference: int
    type: str
    causality: str
    variability: str
    start: str | None
    unit: str | None
    description: str | None
    min: str | None
    offset: int = -1  # FMI 3.0: the element's position in its array variable (-1: a scalar variable)
    size: int = 1  # FMI 3.0: the number of elements of the variable it belongs to


@dataclass(frozen=True)
class FmuInterface:
    """What an FMU file declares, read once from its modelDescription (see :func:`interface`).

    variables: the scalar variables by name. vectors: the element names of each
    variable, grouping structured names base[1] .. base[k] (a scalar maps to
    itself). dependencies: for each output, the inputs it depends on directly
    (ModelStructure/Outputs); initial_dependencies: the same in Initialization
    Mode (InitialUnknowns). An output without a dependencies attribute depends on
    every input (FMI 2); one missing from InitialUnknowns depends on no input there.
    """

    path: str
    model_description: ModelDescription
    variables: dict[str, VariableInfo]
    vectors: dict[str, list[str]]
    dependencies: dict[str, list[str]]
    initial_dependencies: dict[str, list[str]]

    @property
    def model_identifier(self) -> str | None:
        cs = self.model_description.coSimulation
        return cs.modelIdentifier if cs is not None else None


def unsafe_member(names: list[str]) -> str | None:
    """A zip member path that would land outside the extraction folder, described; or None."""
    for name in names:
        parts = PurePosixPath(name.replace("\\", "/")).parts
        if name.startswith(("/", "\\")) or ".." in parts or (parts and ":" in parts[0]):
            return f"unsafe member path {name!r} in the archive (absolute, or leaving its folder)"
    return None


def archive_problem(path: str | Path) -> str | None:
    """Why a file cannot be used as an FMU archive (not a zip, an unsafe member path, no
    modelDescription.xml), or None. Checked before anything is extracted."""
    try:
        with zipfile.ZipFile(path) as zf:
            names = zf.namelist()
    except (OSError, zipfile.BadZipFile) as exc:
        return f"not an FMU (a zip archive): {exc}"
    unsafe = unsafe_member(names)
    if unsafe:
        return unsafe
    if "modelDescription.xml" not in names:
        return "not an FMU: no modelDescription.xml in the archive"
    return None


def interface(path: str | Path) -> FmuInterface:
    """The interface of an FMU file, cached per path and file version (a rebuilt FMU is read afresh)."""
    path = str(path)
    return _interface(path, Path(path).stat().st_mtime_ns)


# FMI 3.0 types as the FMI 2.0 type names used throughout hsi-cosim.
_TYPES3 = {"Float64": "Real", "Float32": "Real", "Int8": "Integer", "UInt8": "Integer", "Int16": "Integer",
           "UInt16": "Integer", "Int32": "Integer", "UInt32": "Integer", "Int64": "Integer", "UInt64": "Integer"}


def _scalars(md: ModelDescription) -> dict[str, VariableInfo]:
    """The scalar variables of a modelDescription; an FMI 3.0 array variable becomes one per element."""
    out: dict[str, VariableInfo] = {}
    for v in md.modelVariables:
        vtype = _TYPES3.get(v.type, v.type)
        shape = [int(d.start) if d.start is not None else 1 for d in getattr(v, "dimensions", None) or []]
        if not shape:
            out[v.name] = VariableInfo(v.name, v.valueReference, vtype, v.causality, v.variability, v.start,
                                       v.unit, v.description, v.min)
            continue
        size = int(np.prod(shape))
        starts = str(v.start).split() if v.start is not None else [None] * size
        for k in range(size):
            name = f"{v.name}[{k + 1}]"
            out[name] = VariableInfo(name, v.valueReference, vtype, v.causality, v.variability, starts[k], v.unit,
                                     v.description, v.min, k, size)
    return out


@cache
def _interface(path: str, mtime_ns: int) -> FmuInterface:
    md = read_model_description(path)
    variables = _scalars(md)
    groups: dict[str, list[tuple[int, str]]] = {}
    for name in variables:
        base, index = split_element(name)
        groups.setdefault(base, []).append((index or 0, name))
    vectors = {base: [name for _, name in sorted(items)] for base, items in groups.items()}
    return FmuInterface(path, md, variables, vectors, _dependencies(md, variables, initial=False),
                        _dependencies(md, variables, initial=True))


def _dependencies(md: ModelDescription, variables: dict[str, VariableInfo], initial: bool) -> dict[str, list[str]]:
    """Output -> the scalar inputs it depends on directly (an FMI 3.0 array's dependencies hold for each element)."""
    elements: dict[str, list[str]] = {}
    for name in variables:
        elements.setdefault(split_element(name)[0] if variables[name].offset >= 0 else name, []).append(name)
    inputs = [n for n, v in variables.items() if v.causality == "input"]
    deps: dict[str, list[str]] = {}
    for u in md.initialUnknowns if initial else md.outputs:
        if u.variable.causality != "output":
            continue
        names = list(inputs) if u.dependencies is None else \
            [e for d in u.dependencies if d.causality == "input" for e in elements[d.name]]
        for e in elements[u.variable.name]:
            deps[e] = names
    for n, v in variables.items():
        if v.causality == "output":
            deps.setdefault(n, [] if initial else list(inputs))
    return deps


@dataclass(frozen=True)
class ValueBuffers:
    """Preallocated ctypes arrays for one batched fmi2GetReal or fmi2SetReal, and a numpy view of the values."""

    value_references: ctypes.Array
    values: ctypes.Array
    view: np.ndarray
    size: int

    @classmethod
    def of(cls, vrs: list[int]) -> ValueBuffers:
        n = len(vrs)
        values = (fmi2Real * n)()
        return cls((fmi2ValueReference * n)(*vrs), values, np.frombuffer(values, dtype=np.float64) if n
                   else np.zeros(0), n)


class FmuInstance:
    """An instantiated FMU with batched, preallocated Real access."""

    def __init__(self, name: str, path: str, unzip_dir: str) -> None:
        self._open(name, path)
        md = self.interface.model_description
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip_dir,
                               modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self._instantiated = False
        self.fatal = False  # after fmi2Fatal the FMI 2.0 standard allows only fmi2FreeInstance
        self._in = self._out = ValueBuffers.of([])

    def _open(self, name: str, path: str) -> None:
        self.interface = interface(path)
        if self.interface.model_description.coSimulation is None:
            raise ValueError(f"{path} is not a co-simulation FMU")
        self.name, self.path, self.time = name, path, 0.0
        self.vars = self.interface.variables
        self.messages: list[str] = []

    # ---- logging and errors -----------------------------------------------------------
    def _log(self, env, instance, status, category, message) -> None:  # noqa: ANN001 - ctypes callback
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
        self.messages.append(f"[{STATUS.get(status, status)}] {text}")

    def failure(self, what: str, exc: Exception | None = None) -> SimulationError:
        """A SimulationError for this instance with the FMU's last log messages."""
        cause = what
        if isinstance(exc, FMICallException):
            self.fatal |= exc.status == 4
            cause += f" returned {STATUS.get(exc.status, exc.status)}"
        elif exc is not None:
            cause += f": {exc}"
        if self.messages:
            cause += " -- " + " | ".join(m.replace("\n", " ") for m in self.messages[-3:])
        return SimulationError(self.name, self.time, cause)

    def call(self, what: str, fn, *args):  # noqa: ANN001
        try:
            return fn(*args)
        except Exception as exc:  # FMICallException, or an OSError from the library
            raise self.failure(what, exc) from None

    # ---- lifecycle --------------------------------------------------------------------
    def instantiate(self, start_time: float, stop_time: float | None) -> None:
        self.call("fmi2Instantiate", self.slave.instantiate, False, self._callbacks, True)
        self._instantiated = True
        # The per-step calls go straight to the library's functions (FMPy has set their argument types),
        # without FMPy's Python wrapper; the status is checked here as FMPy would (above warning: failure).
        dll, self._component = self.slave.dll, self.slave.component
        self._set_real, self._get_real, self._do_step = (getattr(dll, f) for f in ("fmi2SetReal", "fmi2GetReal",
                                                                                    "fmi2DoStep"))
        self.time = start_time
        self.call("fmi2SetupExperiment", self.slave.setupExperiment, None, start_time, stop_time)

    def set_start_values(self, values: dict[str, float | str]) -> None:
        """Set parameters and start values by scalar variable name."""
        reals = [(self.vars[k].valueReference, float(v)) for k, v in values.items() if self.vars[k].type == "Real"]
        strings = [(self.vars[k].valueReference, str(v)) for k, v in values.items() if self.vars[k].type == "String"]
        ints = [(self.vars[k].valueReference, int(v)) for k, v in values.items()
                if self.vars[k].type in ("Integer", "Boolean")]
        if reals:
            self.call("fmi2SetReal", self.slave.setReal, [r for r, _ in reals], [v for _, v in reals])
        if strings:
            self.call("fmi2SetString", self.slave.setString, [r for r, _ in strings],
                      [v for _, v in strings])
        if ints:
            self.call("fmi2SetInteger", self.slave.setInteger, [r for r, _ in ints], [v for _, v in ints])

    def enter_initialization(self) -> None:
        self.call("fmi2EnterInitializationMode", self.slave.enterInitializationMode)

    def exit_initialization(self) -> None:
        self.call("fmi2ExitInitializationMode", self.slave.exitInitializationMode)

    def close(self) -> None:
        """Terminate and free, whatever state the instance is in."""
        if self._instantiated:
            if not self.fatal:
                try:
                    self.slave.terminate()
                except Exception:  # noqa: BLE001 - a failed instance may refuse terminate; free it anyway
                    pass
            try:
                # fmi2FreeInstance without FMPy's dlclose: a pythonfmu library is kept loaded for the life of
                # the process (its code may still be referenced from the shared interpreter), and the next
                # instance of the same extracted FMU reuses it.
                self._free()
            except Exception:  # noqa: BLE001
                pass
            self._instantiated = False

    def _free(self) -> None:
        self.slave.fmi2FreeInstance(self.slave.component)

    # ---- batched real access ----------------------------------------------------------
    def bind(self, inputs: list[str], outputs: list[str]) -> None:
        """Fix the scalar inputs and outputs that set_inputs/get_outputs exchange."""
        self._in = self.buffers(inputs)
        self._out = self.buffers(outputs)
        self.inputs, self.outputs = list(inputs), list(outputs)

    def buffers(self, names: list[str]) -> ValueBuffers:
        """Preallocated buffers for some Real variables (see set_inputs)."""
        return ValueBuffers.of([self.vars[n].valueReference for n in names])

    def set_inputs(self, values: np.ndarray, which: ValueBuffers | None = None) -> None:
        """One batched fmi2SetReal of the bound inputs (or of the subset ``which``)."""
        buf = self._in if which is None else which
        buf.view[:] = values
        self.send(buf)

    def send(self, buf: ValueBuffers) -> None:
        """One batched fmi2SetReal of the values already in ``buf`` (see buffers)."""
        if buf.size:
            status = self._set_real(self._component, buf.value_references, buf.size, buf.values)
            if status > 1:
                raise self.failure("fmi2SetReal", FMICallException("fmi2SetReal", status)) from None

    def get_outputs(self) -> np.ndarray:
        """One batched fmi2GetReal of the bound outputs (a view, valid until the next call)."""
        buf = self._out
        if buf.size:
            status = self._get_real(self._component, buf.value_references, buf.size, buf.values)
            if status > 1:
                raise self.failure("fmi2GetReal", FMICallException("fmi2GetReal", status)) from None
        return buf.view

    def do_step(self, t: float, h: float) -> None:
        status = self._do_step(self._component, t, h, 1)
        if status > 1:
            self.time = t
            raise self.failure(f"fmi2DoStep({t:.6g}, {h:.6g})", FMICallException("fmi2DoStep", status)) from None
        self.time = t + h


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


class Fmu3Instance(FmuInstance):
    """An instantiated FMI 3.0 co-simulation FMU with the interface of :class:`FmuInstance` (scalar names).

    An array input is always set whole: the instance keeps the last value of every element it has set
    (``_inputs``, from the start values on), so a buffer that sets some elements of an array sends the
    others unchanged.
    """

    def __init__(self, name: str, path: str, unzip_dir: str) -> None:
        from fmpy.fmi3 import FMU3Slave, fmi3Boolean, fmi3Float64

        self._open(name, path)
        md = self.interface.model_description
        self.slave = FMU3Slave(guid=md.guid, unzipDirectory=unzip_dir,
                               modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self._instantiated = False
        self.fatal = False
        self._experiment: tuple[float, float | None] = (0.0, None)
        # the last value set of every element of the Real inputs: one record, a view of it per array
        inputs = [v for v in self.vars.values() if v.causality == "input" and v.type == "Real"]
        self._input_record = np.array([float(v.start or 0.0) for v in inputs])
        self._input_at = {(v.valueReference, max(v.offset, 0)): i for i, v in enumerate(inputs)}
        self._inputs: dict[int, np.ndarray] = {}
        for i, v in enumerate(inputs):
            if v.offset <= 0:  # arrays' elements come in order (see _scalars)
                self._inputs[v.valueReference] = self._input_record[i:i + v.size]
        self._flags = [fmi3Boolean() for _ in range(3)]
        self._last_time = fmi3Float64()
        self._in = self._out = self.buffers([])

    def _log(self, env, status, category, message) -> None:  # noqa: ANN001 - ctypes callback
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
        self.messages.append(f"[{STATUS.get(status, status)}] {text}")

    def instantiate(self, start_time: float, stop_time: float | None) -> None:
        self.call("fmi3InstantiateCoSimulation", self.slave.instantiate, False, True, False, False, self._log)
        self._instantiated = True
        dll, self._component = self.slave.dll, self.slave.component
        self._set_real, self._get_real, self._do_step = (getattr(dll, f) for f in ("fmi3SetFloat64",
                                                                                    "fmi3GetFloat64", "fmi3DoStep"))
        self.time = start_time
        self._experiment = (start_time, stop_time)  # FMI 3.0 takes them at fmi3EnterInitializationMode

    def set_start_values(self, values: dict[str, float | str]) -> None:
        arrays: dict[int, np.ndarray] = {}
        strings: list[tuple[int, str]] = []
        for k, value in values.items():
            v = self.vars[k]
            if v.type == "String":
                strings.append((v.valueReference, str(value)))
            elif v.type == "Real":
                if v.valueReference not in arrays:
                    current = self._inputs.get(v.valueReference)
                    arrays[v.valueReference] = current if current is not None else np.array(
                        [float(self.vars[e].start or 0.0) for e in self._elements(v)])
                arrays[v.valueReference][max(v.offset, 0)] = float(value)
            else:
                raise self.failure(f"setting {k}", ValueError(f"{v.type} variables are structural constants"))
        if arrays:
            self.call("fmi3SetFloat64", self.slave.setFloat64, list(arrays),
                      [x for a in arrays.values() for x in a.tolist()])
        if strings:
            self.call("fmi3SetString", self.slave.setString, [r for r, _ in strings], [v for _, v in strings])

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
        """Buffers for some Real scalars: whole arrays go to and from the FMU (see the class)."""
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
        status = self._set_real(self._component, buf.value_references, buf.count, buf.values, buf.size)
        if status > 1:
            raise self.failure("fmi3SetFloat64", FMICallException("fmi3SetFloat64", status)) from None

    def get_outputs(self) -> np.ndarray:
        buf = self._out
        if buf.size:
            status = self._get_real(self._component, buf.value_references, buf.count, buf.values, buf.size)
            if status > 1:
                raise self.failure("fmi3GetFloat64", FMICallException("fmi3GetFloat64", status)) from None
            if buf.positions is not None:
                buf.full.take(buf.positions, out=buf.view)
        return buf.view

    def do_step(self, t: float, h: float) -> None:
        event, terminate, early = self._flags
        status = self._do_step(self._component, t, h, True, ctypes.byref(event), ctypes.byref(terminate),
                               ctypes.byref(early), ctypes.byref(self._last_time))
        if status > 1:
            self.time = t
            raise self.failure(f"fmi3DoStep({t:.6g}, {h:.6g})", FMICallException("fmi3DoStep", status)) from None
        self.time = t + h


_EXTRACTED: dict[tuple[str, int], str] = {}


def _remove_extracted() -> None:
    for d in _EXTRACTED.values():
        shutil.rmtree(d, ignore_errors=True)


atexit.register(_remove_extracted)


def open_instance(name: str, path: str) -> FmuInstance:
    """An instance of an FMU file, extracted once per process (and per file version).

    Instances of one FMU share the extracted folder and its loaded library; the
    folders are removed when the process ends (see FmuInstance.close).
    """
    path = str(Path(path).resolve())
    key = (path, Path(path).stat().st_mtime_ns)  # a rebuilt FMU is extracted afresh
    if key not in _EXTRACTED:
        _EXTRACTED[key] = extract(path)
    cls = Fmu3Instance if interface(path).model_description.fmiVersion.startswith("3") else FmuInstance
    return cls(name, path, _EXTRACTED[key])
