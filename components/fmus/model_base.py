"""The base every hsi-cosim FMU derives from, whatever its FMI version: the life cycle and the FMU state.

An FMU author needs this module's :class:`HsiModel` hooks and ``declarations`` (:class:`Var`,
the parameter checks). The rest of the machinery lives beside it: ``description`` writes the
modelDescription's common parts from the Var list, ``access`` maps valueReference lists onto the
attributes, ``derivatives`` keeps the input and output derivatives, ``guard`` balances pythonfmu's
double release after an exception.

:class:`HsiModel` imports neither pythonfmu nor pythonfmu3: ``slave_base``
(FMI 2.0, a vector is one scalar variable per element) and ``slave_base3``
(FMI 3.0, a vector is one array variable) put it on their library's slave
class, and each writes its own modelDescription from the same declarations.
The FMU scripts import ``slave_base``; ``fmu_build`` points an FMI 3.0 build's
copy at ``slave_base3``.

Input and output derivatives (FMI 2.0): ``derivatives``.

Life cycle and hook order: parameters may be set until exitInitializationMode.
``configure()`` runs once the parameters are needed (at exitInitializationMode, or
at the first output read in Initialization Mode), and again after a parameter
changes; ``bind_kernels()`` after each configure and after a state is restored;
``start()`` at exitInitializationMode. Each doStep(t, h) calls ``compute_outputs()``
if the outputs are stale, then ``advance(t, h)``; outputs are recomputed lazily
on the first getReal after an input changed or a step was taken. The FMU state
(getFMUstate) is declared: a deep copy of every variable's value, the life
cycle, and the attributes the model names in ``STATE`` (delay buffers,
integrator states, adaptive estimates); ``NOT_STATE`` names what a model makes
that is derived or cannot be copied, and an attribute made after instantiation
that is in neither fails getFMUstate, naming it. It serializes with pickle.

Errors: a parameter that makes no sense raises :class:`ParameterError` when the
FMU initializes; an exception inside doStep is logged with its text (category
logStatusError) and doStep returns fmi2Discard; an exception inside getReal
(e.g. a singular Jacobian) reaches the host's logger with fmi2Error (fmi2Fatal
where pythonfmu serves the call, see components/fmus/access.py) -- except in
Initialization Mode, where a host may read outputs before it has set consistent
inputs: there the failure is logged as a warning and the outputs are left as
they are.
"""
from __future__ import annotations

import copy
import json
import pickle
from pathlib import Path
from typing import Any, ClassVar

import numpy as np

from components.fmus.access import Plan, ValueAccess, offer_direct_access
from components.fmus.declarations import (
    UNITS,
    ParameterError,
    Status,
    Var,
    all_finite,
    fmt,
    positive,
    require,
    robot_labels,
)
from components.fmus.derivatives import Derivatives
from components.fmus.description import Description
from components.fmus.guard import _balance_release, fmi_call


def _flag(index: int) -> property:
    """A boolean attribute kept as byte ``index`` of the instance's ``_flags`` bytearray."""
    return property(lambda self: self._flags[index] != 0,
                    lambda self, value: self._flags.__setitem__(index, value))


class HsiModel(Description, ValueAccess, Derivatives):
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
    # Whether the model uses input derivatives within a step (the modelDescription's canInterpolateInputs).
    INTERPOLATES_INPUTS: ClassVar[bool] = False
    # The highest order of output derivatives the model gives (the modelDescription's maxOutputDerivativeOrder,
    # FMI 2.0): 0 none, else compute_output_rates() fills output_rate(name) for each output.
    OUTPUT_DERIVATIVE_ORDER: ClassVar[int] = 0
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
        self._make_rates(vectors)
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
        # [stale, initializing, interpolating, rates fresh]: one bytearray, so that the FMU's loader reads and
        # writes them in C (see _stale)
        self._flags = bytearray(4)
        self._configured = False
        self._stale = True
        self._plans: dict[tuple[int, ...], Plan] = {}
        self._last_get: tuple[list[int] | None, Plan | None] = (None, None)  # (list, plan) of the last call
        self._last_set: tuple[list[int] | None, Plan | None] = (None, None)
        offer_direct_access(self)

    # The outputs are stale when an input they depend on, the time or the state changed since they were
    # computed; the loader's direct access (components/fmus/access.py) reads and sets the flags as well.
    _initializing = _flag(1)
    _interpolating = _flag(2)  # input derivatives were given for the step to come
    # the output derivatives are those of the present outputs, inputs and input derivatives: any set, a stale
    # output and new input derivatives clear it (the loader's fmi2GetRealOutputDerivatives then reads them
    # without calling Python)
    _rates_fresh = _flag(3)

    def _set_stale(self, value: bool) -> None:
        self._flags[0] = value
        if value:
            self._flags[3] = 0

    _stale = property(lambda self: self._flags[0] != 0, _set_stale)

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
        except BaseException as exc:  # an interrupt inside the step: said, and the step refused like a failure
            # (leaving through pythonfmu would release its references twice, and the host would learn nothing)
            self.log(f"{self.instance_name}: doStep at t={current_time:.9g}: interrupted by {type(exc).__name__}; "
                     "the step did not complete", Status.error)
            return False
        finally:
            self._flags[2] = 0  # _interpolating: input derivatives hold for one step (the loader zeroes them
            # before it writes the next step's)
        self.time = current_time + step_size
        self._stale = True
        return True

    def _ensure_configured(self) -> None:
        if not self._configured:
            if "_init_attributes" not in self.__dict__:  # before the model makes its own (see FMU state)
                self._init_attributes = frozenset(self.__dict__) | {"_init_attributes"}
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
            if self._flags[2] and self.OUTPUT_DERIVATIVE_ORDER:  # a host that extrapolates asks for them next
                self.compute_output_rates()
                self._rates_fresh = True

    # ---- FMU state -------------------------------------------------------------------
    # The state is declared: every variable's value, the life cycle below, and the model's own STATE.
    # A model names in NOT_STATE what it makes that is derived or cannot be copied (kernel arguments, a
    # socket); an attribute that a model makes after instantiation and declares in neither fails
    # getFMUstate, naming it, instead of being left out silently.
    STATE: ClassVar[tuple[str, ...]] = ()
    NOT_STATE: ClassVar[tuple[str, ...]] = ()
    _LIFECYCLE: ClassVar[tuple[str, ...]] = ("time", "_configured", "_flags")

    def _state_names(self) -> list[str]:
        undeclared = set(self.__dict__) - self._made_at_init() - set(self.STATE) - set(self.NOT_STATE)
        if undeclared:
            raise TypeError(f"{type(self).__name__}: attributes {sorted(undeclared)} are neither in STATE nor in "
                            "NOT_STATE; declare them (components/fmus/model_base.py, FMU state)")
        scalars = [v.name for v in self._vars if v.name not in self._offset]
        return ["_store", *self._LIFECYCLE, *scalars, *(k for k in self.STATE if k in self.__dict__)]

    def _made_at_init(self) -> frozenset[str]:
        """The attributes the instance had before the model first configured (its fixed description)."""
        return self.__dict__.get("_init_attributes") or frozenset(self.__dict__)

    @fmi_call
    def _get_fmu_state(self) -> dict[str, Any]:
        # the vector attributes are views of _store, which the state holds once
        return copy.deepcopy({k: self.__dict__[k] for k in self._state_names()})

    @fmi_call
    def _set_fmu_state(self, state: dict[str, Any]) -> None:
        state = copy.deepcopy(state)
        self._store[:] = state.pop("_store")  # in place: the views stay attached
        self._flags[:] = state.pop("_flags")  # in place: the loader holds the buffers
        self._flags[2] = self._flags[3] = 0  # input derivatives are not state: a host gives them again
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


__all__ = ["UNITS", "HsiModel", "ParameterError", "Plan", "Status", "Var", "_balance_release", "all_finite",
           "fmi_call", "fmt", "positive", "require", "robot_labels"]
