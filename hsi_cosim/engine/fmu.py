"""FMU files and instances: an FMU's declared interface, and one instance driven through FMPy.

:func:`interface` reads a modelDescription once per file version. An
:class:`FmuInstance` drives fmpy.fmi2.FMU2Slave. Value references are resolved once; each batched getReal/setReal reuses
preallocated ctypes buffers. Log messages of the FMU are collected per
instance so that a failure can be reported with the FMU's own words.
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


@cache
def _interface(path: str, mtime_ns: int) -> FmuInterface:
    md = read_model_description(path)
    variables = {v.name: VariableInfo(v.name, v.valueReference, v.type, v.causality, v.variability, v.start,
                                      v.unit, v.description, v.min) for v in md.modelVariables}
    groups: dict[str, list[tuple[int, str]]] = {}
    for name in variables:
        base, index = split_element(name)
        groups.setdefault(base, []).append((index or 0, name))
    vectors = {base: [name for _, name in sorted(items)] for base, items in groups.items()}
    return FmuInterface(path, md, variables, vectors, _dependencies(md, initial=False),
                        _dependencies(md, initial=True))


def _dependencies(md: ModelDescription, initial: bool) -> dict[str, list[str]]:
    inputs = [v.name for v in md.modelVariables if v.causality == "input"]
    deps: dict[str, list[str]] = {}
    for u in md.initialUnknowns if initial else md.outputs:
        if u.variable.causality != "output":
            continue
        if u.dependencies is None:
            deps[u.variable.name] = list(inputs)
        else:
            deps[u.variable.name] = [d.name for d in u.dependencies if d.causality == "input"]
    for v in md.modelVariables:
        if v.causality == "output":
            deps.setdefault(v.name, [] if initial else list(inputs))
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
        self.interface = interface(path)
        md = self.interface.model_description
        if md.coSimulation is None:
            raise ValueError(f"{path} is not a co-simulation FMU")
        self.name, self.path, self.time = name, path, 0.0
        self.vars = self.interface.variables
        self.messages: list[str] = []
        self._callbacks = fmi2CallbackFunctions()
        self._callbacks.logger = fmi2CallbackLoggerTYPE(self._log)
        self._callbacks.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._callbacks.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.slave = FMU2Slave(guid=md.guid, unzipDirectory=unzip_dir,
                               modelIdentifier=md.coSimulation.modelIdentifier, instanceName=name)
        self._instantiated = False
        self.fatal = False  # after fmi2Fatal the FMI 2.0 standard allows only fmi2FreeInstance
        self._in = self._out = ValueBuffers.of([])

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
                self.slave.fmi2FreeInstance(self.slave.component)
            except Exception:  # noqa: BLE001
                pass
            self._instantiated = False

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
    return FmuInstance(name, path, _EXTRACTED[key])
