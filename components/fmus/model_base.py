"""Common machinery of the hsi-cosim FMUs, whatever their FMI version.

One declaration per FMU, a list of :class:`Var`, is the single source of truth
for the modelDescription (names, causality, variability, units, descriptions,
ModelStructure with true output dependencies and InitialUnknowns) and for the
class docstring's interface table. Values live in numpy arrays named after the
variables; getReal/setReal address them through a value-reference table.

:class:`HsiModel` imports neither pythonfmu nor pythonfmu3: ``slave_base``
(FMI 2.0, a vector is one scalar variable per element) and ``slave_base3``
(FMI 3.0, a vector is one array variable) put it on their library's slave
class, and each writes its own modelDescription from the same declarations.
The FMU scripts import ``slave_base``; ``fmu_build`` points an FMI 3.0 build's
copy at ``slave_base3``.

Lifecycle: parameters may be set until exitInitializationMode. Outputs are
recomputed lazily on the first getReal after an input changed or a step was
taken. The FMU state (getFMUstate) is a deep copy of every attribute that is not
part of the fixed interface description, so delay buffers, integrator states and
adaptive estimates are included; it serializes with pickle.

Errors: a parameter that makes no sense raises :class:`ParameterError` when the
FMU initializes; an exception inside doStep is logged with its text (category
logStatusError) and doStep returns fmi2Discard; an exception inside getReal
(e.g. a singular Jacobian) propagates, and pythonfmu reports its text as
fmi2Fatal -- except in Initialization Mode, where a host may read outputs before
it has set consistent inputs: there the failure is logged as a warning and the
outputs are left as they are.
"""
from __future__ import annotations

import copy
import ctypes
import enum
import functools
import json
import math
import pickle
from dataclasses import dataclass
from pathlib import Path
from typing import Any, ClassVar
from xml.etree.ElementTree import Element, SubElement

import numpy as np


class Status(enum.IntEnum):
    """FMI status codes (the same numbers in FMI 2.0 and 3.0), for log messages."""

    ok = 0
    warning = 1
    discard = 2
    error = 3
    fatal = 4


# SI base-unit exponents of every unit the FMUs use (UnitDefinitions, the same in FMI 2.0 and 3.0).
UNITS: dict[str, dict[str, int]] = {
    "s": {"s": 1},
    "1/s": {"s": -1},
    "m": {"m": 1},
    "m2": {"m": 2},
    "m/s": {"m": 1, "s": -1},
    "m2/s": {"m": 2, "s": -1},
    "rad": {"rad": 1},
    "rad/s": {"rad": 1, "s": -1},
    "kg": {"kg": 1},
    "kg.m2": {"kg": 1, "m": 2},
    "kg/s": {"kg": 1, "s": -1},
    "m/s2": {"m": 1, "s": -2},
    "N": {"kg": 1, "m": 1, "s": -2},
    "N/m": {"kg": 1, "s": -2},
    "N.s/m": {"kg": 1, "s": -1},
    "N.m": {"kg": 1, "m": 2, "s": -2},
}


class ParameterError(ValueError):
    """A parameter value that makes no sense; the message names the parameter."""

    def __init__(self, name: str, why: str) -> None:
        super().__init__(f"parameter {name}: {why}")
        self.name = name


@dataclass(frozen=True)
class Var:
    """One interface variable (a vector when size is given: name[1] .. name[size]).

    causality: "input", "output", "parameter", "calculatedParameter" or
    "local" (a structural constant). depends: for outputs, the inputs the output
    depends on directly (empty: no direct feedthrough). init_depends: the inputs
    it depends on in Initialization Mode (default: depends).
    """

    name: str
    causality: str
    description: str
    unit: str | None = None
    size: int | None = None
    start: Any = 0.0
    type: str = "Real"
    depends: tuple[str, ...] = ()
    init_depends: tuple[str, ...] | None = None
    labels: tuple[str, ...] | None = None
    min: float | None = None

    @property
    def elements(self) -> list[str]:
        if self.size is None:
            return [self.name]
        return [f"{self.name}[{i + 1}]" for i in range(self.size)]

    def element_description(self, k: int) -> str:
        if self.size is None:
            return self.description
        label = self.labels[k] if self.labels else f"element {k + 1}"
        return f"{self.description} ({label})"

    def initial_value(self) -> Any:
        if self.type == "String":
            return str(self.start)
        if self.type == "Integer":
            return int(self.start)
        if self.size is None:
            return float(self.start)
        return np.array(np.broadcast_to(np.asarray(self.start, dtype=float), (self.size,)))


def robot_labels(n: int, r: int) -> tuple[str, ...]:
    """Labels of a robot-major vector of n robots with r coordinates each."""
    return tuple(f"robot {i + 1}, coordinate {j + 1}" for i in range(n) for j in range(r))


def _fmt(x: float) -> str:
    return f"{x:.16g}"


def fmi_call(method):  # decorator
    """Let an exception leave an FMI call safely (see HsiModel.DOUBLE_RELEASE_ON_ERROR); its text reaches the host."""

    @functools.wraps(method)
    def wrapper(self, *args):
        try:
            return method(self, *args)
        except Exception:
            _balance_release(self)
            raise

    return wrapper


def _balance_release(slave: Any) -> None:
    """Before an exception leaves an FMI call: the extra references of HsiModel.DOUBLE_RELEASE_ON_ERROR."""
    if slave.DOUBLE_RELEASE_ON_ERROR:
        for obj in (type(slave), slave, slave.log_queue):
            ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))


@dataclass(frozen=True)
class _Plan:
    """How a getReal/setReal valueReference list maps onto the FMU's attributes.

    runs: (attribute, indices, count) per run of one variable; indices are a slice for
    consecutive elements of a vector, an index array otherwise, None for a scalar.
    flat: the list's vector elements as positions in the vector store (slice or index array;
    None if there are none); scalars: (position in the list, attribute) of its scalar variables.
    The flags say whether writing the list changes a parameter, or an input that some output
    depends on directly while running or in Initialization Mode (only they make outputs stale).
    """

    kind: str
    runs: list[tuple[str, Any, int]]
    flat: slice | np.ndarray | None
    scalars: list[tuple[int, str]]
    parameters: bool
    feedthrough: bool
    feedthrough_init: bool


class HsiModel:
    """Base class of the hsi-cosim FMUs, before an FMI version's slave class (see the module). Subclasses define:

    - ``STRUCTURE``: default structural parameters (fixed when the FMU is built);
    - ``interface(structure)``: the list of :class:`Var`;
    - ``configure()``: check parameters (raise ParameterError) and build the model;
    - ``compute_outputs()``: outputs from inputs and state at ``self.time``;
    - ``advance(t, h)``: the state from t to t + h with inputs held.
    - optionally ``start()``: commit the initial state at exitInitializationMode.
    """

    STRUCTURE: ClassVar[dict[str, int]] = {}
    model_description: ClassVar[str] = ""
    # pythonfmu 0.7.0 and pythonfmu3 0.3.4 release their references to the slave class, the instance and the
    # log queue once when a Python call raises (PySlaveInstance::handle_py_exception) and again when the
    # instance is freed, without clearing them: the second release corrupts memory. One extra reference taken
    # before an exception leaves the FMU balances it. Set by the FMI version's slave class.
    DOUBLE_RELEASE_ON_ERROR: ClassVar[bool] = False

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self.description = self.model_description
        self.author = "hsi-cosim"
        self.license = "MIT"
        build = self._read_build(kwargs.get("resources"))
        self.structure = {**self.STRUCTURE, **build.get("structure", {})}
        self._vars = self.declared(self.structure)
        self._refs: dict[str, list[tuple[str, int]]] = {"Real": [], "Integer": [], "String": []}
        # Every Real vector lives in one contiguous store and its attribute is a view of it, so a
        # getReal/setReal of vector elements is one numpy operation. Models write vectors in place.
        vectors = [v for v in self._vars if v.type == "Real" and v.size is not None]
        self._store = np.zeros(sum(v.size for v in vectors))
        self._offset: dict[str, int] = {}
        first = 0
        for var in vectors:
            self._offset[var.name] = first
            view = self._store[first:first + var.size]
            view[:] = var.initial_value()
            setattr(self, var.name, view)
            first += var.size
        for var in self._vars:
            if var.name not in self._offset:
                setattr(self, var.name, var.initial_value())
            for k in range(len(var.elements)):
                self._refs[var.type].append((var.name, -1 if var.size is None else k))
        self._vr_base = self._value_references()
        self._apply_start(build.get("start", {}))
        # inputs some output depends on directly (running / in Initialization Mode): only they make outputs stale
        outputs = [v for v in self._vars if v.causality == "output"]
        self._feedthrough = {d for v in outputs for d in v.depends}
        self._feedthrough_init = {d for v in outputs for d in (v.depends if v.init_depends is None else v.init_depends)}
        self._parameters = {v.name for v in self._vars if v.causality == "parameter"}
        self._has_outputs = any(v.causality == "output" for v in self._vars)
        self.time = 0.0
        self._initializing = False
        self._configured = False
        self._stale = True
        self._plans: dict[tuple[int, ...], _Plan] = {}
        self._last_get: tuple[list[int] | None, _Plan | None] = (None, None)  # (list, plan) of the last call
        self._last_set: tuple[list[int] | None, _Plan | None] = (None, None)

    # ---- structure ------------------------------------------------------------------
    @classmethod
    def interface(cls, structure: dict[str, int]) -> list[Var]:
        raise NotImplementedError

    @classmethod
    def declared(cls, structure: dict[str, int]) -> list[Var]:
        """The variables of the modelDescription: ``interface`` and what the FMI version adds."""
        return cls.interface(structure)

    @classmethod
    def structure_file(cls) -> str:
        return f"{cls.__module__.rsplit('.', 1)[-1]}.structure.json"

    def _read_build(self, resources: str | None) -> dict[str, Any]:
        """What fmu_build wrote into the resources: the structure and start values fixed at build time."""
        if resources:
            path = Path(resources) / self.structure_file()
            if path.is_file():
                return json.loads(path.read_text())
        return {}

    def _apply_start(self, values: dict[str, float | str]) -> None:
        """Start values given at build time (scalar names), e.g. a scenario's, written into the modelDescription."""
        elements = {e: (v, k) for v in self._vars for k, e in enumerate(v.elements)}
        for element, value in values.items():
            var, k = elements[element]
            if var.type == "String":
                setattr(self, var.name, str(value))
            elif var.size is None:
                setattr(self, var.name, float(value))
            else:
                getattr(self, var.name)[k] = float(value)

    def _attributes(self, var: Var) -> dict[str, str]:
        """causality, variability and initial of a variable (the same rules in FMI 2.0 and 3.0)."""
        discrete = "continuous" if var.type == "Real" else "discrete"
        return {"parameter": dict(causality="parameter", variability="fixed", initial="exact"),
                "calculatedParameter": dict(causality="calculatedParameter", variability="fixed",
                                            initial="calculated"),
                "local": dict(causality="local", variability="constant", initial="exact"),
                "input": dict(causality="input", variability=discrete),
                "output": dict(causality="output", variability=discrete, initial="calculated"),
                "independent": dict(causality="independent", variability="continuous")}[var.causality]

    def _common_xml(self, root: Element) -> None:
        """UnitDefinitions and LogCategories (the same elements in FMI 2.0 and 3.0)."""
        used = sorted({v.unit for v in self._vars if v.unit})
        if used:
            units = SubElement(root, "UnitDefinitions")
            for name in used:
                SubElement(SubElement(units, "Unit", name=name), "BaseUnit",
                           {k: str(e) for k, e in UNITS[name].items()})
        cats = SubElement(root, "LogCategories")
        for name, text in self.log_categories.items():
            SubElement(cats, "Category", name=name, description=text)

    def _unknowns(self) -> tuple[list[Var], list[tuple[Var, tuple[str, ...]]]]:
        """ModelStructure: the outputs, and the initial unknowns with their inputs in Initialization Mode."""
        outputs = [v for v in self._vars if v.causality == "output"]
        initial = [(v, v.depends if v.init_depends is None else v.init_depends)
                   for v in self._vars if v.causality in ("output", "calculatedParameter")]
        return outputs, initial

    def _value_references(self) -> dict[str, int]:
        """First valueReference of each variable; Real, Integer and String count separately."""
        base: dict[str, int] = {}
        count = {"Real": 0, "Integer": 0, "String": 0}
        for var in self._vars:
            base[var.name] = count[var.type]
            count[var.type] += len(var.elements)
        return base

    @classmethod
    def description_size(cls, structure: dict[str, int]) -> tuple[int, int]:
        """(scalar variables, dependency entries of ModelStructure) of the modelDescription for a structure.

        The entries grow with (outputs x inputs): FMI 2 lists dependencies per scalar, so a large
        swarm's description is large before any simulation runs.
        """
        vars_ = cls.interface(structure)
        size = {v.name: len(v.elements) for v in vars_}
        params = sum(size[v.name] for v in vars_ if v.causality == "parameter")
        entries = 0
        for v in vars_:
            if v.causality in ("output", "calculatedParameter"):
                init = v.depends if v.init_depends is None else v.init_depends
                entries += size[v.name] * (sum(size[d] for d in v.depends) + params + sum(size[d] for d in init))
        return sum(size.values()), entries

    @classmethod
    def interface_doc(cls, structure: dict[str, int] | None = None) -> str:
        """The interface table of the class docstring, generated from ``interface``."""
        st = dict(cls.STRUCTURE, **(structure or {}))
        lines = [f"Interface (sizes for the structure {st}):", ""]
        for var in cls.interface(st):
            size = "" if var.size is None else f"[{var.size}]"
            unit = f" [{var.unit}]" if var.unit else ""
            extra = ""
            if var.causality == "output":
                extra = f"; feedthrough from {', '.join(var.depends)}" if var.depends else "; no direct feedthrough"
                if var.init_depends is not None and var.init_depends != var.depends:
                    extra += f"; at initialization from {', '.join(var.init_depends) or 'parameters only'}"
            elif var.causality in ("parameter", "input"):
                start = var.start if var.type == "String" or np.ndim(var.start) == 0 else list(var.start)
                extra = f"; default {start!r}"
            lines.append(f"- {var.causality} {var.name}{size}{unit}: {var.description}{extra}")
        return "\n".join(lines)

    def __init_subclass__(cls, **kwargs: Any) -> None:
        super().__init_subclass__(**kwargs)
        if cls.STRUCTURE is not HsiModel.STRUCTURE or "interface" in cls.__dict__:
            cls.__doc__ = (cls.__doc__ or "") + "\n\n" + cls.interface_doc()

    # ---- FMI calls ---------------------------------------------------------------------
    def setup_experiment(self, start_time: float, stop_time: float | None = None,
                         tolerance: float | None = None) -> None:
        self.time = float(start_time)
        self._stale = True

    @fmi_call
    def enter_initialization_mode(self) -> None:
        self._initializing = True

    @fmi_call
    def exit_initialization_mode(self) -> None:
        self._initializing = False
        self._ensure_configured()
        self.start()
        self._stale = True

    def do_step(self, current_time: float, step_size: float) -> bool:
        try:
            if not self._configured:
                self._ensure_configured()
            if self._stale:
                self.compute_outputs()
                self._stale = False
            self.advance(current_time, step_size)
        except Exception as exc:  # every failure must reach the host's logger
            self.log(f"{self.instance_name}: doStep at t={current_time:.9g}: {type(exc).__name__}: {exc}",
                     Status.error)
            return False
        self.time = current_time + step_size
        self._stale = True
        return True

    def _ensure_configured(self) -> None:
        if not self._configured:
            for var in self._vars:
                if var.causality == "parameter" and var.type == "Real":
                    value = np.asarray(getattr(self, var.name))
                    if not np.all(np.isfinite(value)):
                        raise ParameterError(var.name, f"must be finite, got {value.tolist()}")
                    if var.min is not None and np.any(value < var.min):
                        raise ParameterError(var.name, f"must be >= {var.min:g}, got {value.tolist()}")
            self.configure()
            self.bind_kernels()
            self._configured = True

    def _refresh(self) -> None:
        if self._stale:
            if self._initializing:
                # A host may read outputs in Initialization Mode before it has set consistent inputs
                # (libcosim does): report, keep the outputs as they are, and recompute once inputs change.
                try:
                    self._ensure_configured()
                    self.compute_outputs()
                except Exception as exc:  # not an error yet; doStep will raise if it persists
                    self.log(f"{self.instance_name}: outputs not computable from the present inputs in "
                             f"Initialization Mode ({type(exc).__name__}: {exc}); left unchanged", Status.warning)
                    return
            else:
                self._ensure_configured()
                self.compute_outputs()
            self._stale = False

    def _plan(self, vrs: list[int], kind: str) -> _Plan:
        """The plan of a valueReference list (see :class:`_Plan`), made once per list."""
        key = (kind, *vrs)
        plan = self._plans.get(key)
        if plan is None:
            plan = self._plans[key] = self._make_plan(vrs, kind)
        return plan

    def _make_plan(self, vrs: list[int], kind: str) -> _Plan:
        refs = self._refs[kind]
        runs: list[tuple[str, list[int] | None]] = []
        for vr in vrs:
            if not 0 <= vr < len(refs):
                raise KeyError(f"{self.instance_name}: no {kind} variable with valueReference {vr}")
            name, k = refs[vr]
            if runs and runs[-1][0] == name and k >= 0:
                runs[-1][1].append(k)
            else:
                runs.append((name, [k] if k >= 0 else None))
        names = {name for name, _ in runs}
        flat, scalars = None, []
        if kind == "Real":
            flat = _indices([self._offset[name] + k for name, ks in runs if ks is not None for k in ks] or None)
            scalars = [(pos, refs[vr][0]) for pos, vr in enumerate(vrs) if refs[vr][1] < 0]
        return _Plan(kind, [(name, _indices(ks), 1 if ks is None else len(ks)) for name, ks in runs], flat, scalars,
                     bool(names & self._parameters), bool(names & self._feedthrough),
                     bool(names & self._feedthrough_init))

    def _get_reals(self, plan: _Plan) -> list[float]:
        """The Real values of a plan's list (outputs recomputed first if stale)."""
        if self._stale and self._has_outputs:
            self._refresh()
        out: list[float] = [] if plan.flat is None else self._store[plan.flat].tolist()
        for pos, name in plan.scalars:
            out.insert(pos, float(getattr(self, name)))
        return out

    def _set_reals(self, plan: _Plan, values: list[float]) -> None:
        if not plan.scalars:
            if plan.flat is not None:
                self._store[plan.flat] = values
        else:
            pos = 0
            for name, ks, count in plan.runs:
                if ks is None:
                    setattr(self, name, float(values[pos]))
                else:
                    getattr(self, name)[ks] = values[pos:pos + count]
                pos += count
        self._touch(plan)

    def _get_others(self, plan: _Plan) -> list[Any]:
        """Integer or String values of a plan's list."""
        cast = str if plan.kind == "String" else int
        return [cast(getattr(self, name)) for name, _, _ in plan.runs]

    def _set_others(self, plan: _Plan, values: list[Any]) -> None:
        if plan.kind == "Integer":
            names = ", ".join(name for name, _, _ in plan.runs)
            raise KeyError(f"{self.instance_name}: {names}: structural constants, fixed when the FMU is built")
        for (name, _, _), value in zip(plan.runs, values):
            setattr(self, name, str(value))
        self._touch(plan)

    def _touch(self, plan: _Plan) -> None:
        if plan.parameters:
            self._configured = False
            self._stale = True
        elif plan.feedthrough_init if self._initializing else plan.feedthrough:
            self._stale = True

    # ---- FMU state -------------------------------------------------------------------
    _NOT_STATE: ClassVar[frozenset[str]] = frozenset(
        {"vars", "log_queue", "resources", "visible", "guid", "instance_name", "structure",
         "_vars", "_refs", "_vr_base", "_parameters", "_has_outputs", "_plans", "_last_get", "_last_set",
         "_feedthrough", "_feedthrough_init", "logger", "_offset", "_kernel_args", "_vr3"})

    @fmi_call
    def _get_fmu_state(self) -> dict[str, Any]:
        # the vector attributes are views of _store, which the state holds once
        return copy.deepcopy({k: v for k, v in self.__dict__.items()
                              if k not in self._NOT_STATE and k not in self._offset})

    @fmi_call
    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        state = copy.deepcopy(state)
        self._store[:] = state.pop("_store")  # in place: the views stay attached
        self.__dict__.update(state)
        if self._configured:
            self.bind_kernels()  # the restored arrays are new objects

    @staticmethod
    def _fmu_state_to_bytes(state: dict[str, Any]) -> bytes:
        return pickle.dumps(state)

    @staticmethod
    def _fmu_state_from_bytes(state: bytes) -> dict[str, Any]:
        return pickle.loads(state)

    # ---- model hooks -----------------------------------------------------------------
    def configure(self) -> None:
        """Check the parameters (raise ParameterError) and build the model objects."""

    def bind_kernels(self) -> None:
        """Prepare the arguments of per-step compiled kernels once (after configure, and after a state is
        restored): the vectors are views of the store, so the same objects serve every step."""

    def start(self) -> None:
        """Commit the initial state at exitInitializationMode (inputs are known then)."""

    def compute_outputs(self) -> None:
        """Set the outputs for the inputs and state at self.time."""

    def advance(self, t: float, h: float) -> None:
        """Advance the state from t to t + h with the inputs held."""


def _indices(ks: list[int] | None) -> slice | np.ndarray | None:
    """A slice for consecutive element indices (a view), else an index array; None for a scalar."""
    if ks is None:
        return None
    if ks == list(range(ks[0], ks[0] + len(ks))):
        return slice(ks[0], ks[0] + len(ks))
    return np.array(ks)


def all_finite(*arrays: np.ndarray) -> bool:
    """Whether every value is finite.

    A finite sum means finite elements (a NaN or an infinity makes the sum non-finite). Summed as
    Python floats it costs 0.3 us for 16 values against 1.0 us for np.isfinite(a).all() and, unlike
    numpy's sum, warns of no overflow; only when the sum is not finite is each element checked.
    """
    for a in arrays:
        if not (math.isfinite(sum(a.ravel().tolist())) or np.isfinite(a).all()):
            return False
    return True


def require(condition: bool, name: str, why: str) -> None:
    """Raise ParameterError(name, why) unless condition holds."""
    if not condition:
        raise ParameterError(name, why)


def positive(name: str, value: Any) -> None:
    require(bool(np.all(np.asarray(value) > 0.0)), name, f"must be > 0, got {np.asarray(value).tolist()}")


__all__ = ["HsiModel", "ParameterError", "Status", "Var", "all_finite", "positive", "require", "robot_labels"]
