"""The FMI 2.0 slave class of the hsi-cosim FMUs: :class:`HsiModel` on pythonfmu's Fmi2Slave.

FMI 2.0 has scalar variables only: a vector ``q_r`` of the declarations is the
scalars ``q_r[1]`` .. ``q_r[rn]``, each with its own valueReference (Real,
Integer and String count separately), and ModelStructure lists dependencies
per scalar. The FMU scripts import their base class from here;
``slave_base3`` is the same for FMI 3.0.
"""
from __future__ import annotations

import ctypes
import datetime
import sys
import uuid
from typing import Any
from xml.etree.ElementTree import Element, SubElement

import pythonfmu
from pythonfmu import Fmi2Slave as _PythonFmuSlave

from components.fmus.declarations import FILE_TYPE
from components.fmus.model_base import (
    HsiModel,
    ParameterError,
    Plan,
    Status,
    Var,
    _balance_release,
    all_finite,
    fmi_call,
    fmt,
    positive,
    require,
    robot_labels,
)
from components.fmus.pythonfmu_contract import RELEASES

# The release whose faults the workarounds below are for (components/fmus/pythonfmu_contract.py)
_FAULTY_RELEASE = pythonfmu.__version__ == RELEASES[2][1]


def keep_globals(namespace: dict) -> None:
    """One reference more to an FMU script's globals, taken each time the script runs (fmu_build appends the call).

    pythonfmu 0.7.0's findClass runs the script's text again at every instantiation and then releases the
    module's dict, a borrowed reference (PyModule_GetDict): one reference lost per instance, so that the dict
    is freed while the module still holds it when the interpreter tears modules down.
    """
    if _FAULTY_RELEASE:
        ctypes.pythonapi.Py_IncRef(ctypes.py_object(namespace))


class _Named:
    """An entry of the stand-in's __mro__: its repr is the one text given, the same object at every call."""

    def __init__(self, text: str) -> None:
        self.text = text

    def __repr__(self) -> str:
        return self.text


class _StandInType(type):
    """The stand-in's type: its __mro__, as an attribute, is two entries that findClass reads as "a class
    deriving from Fmi2Slave" (its match needs the name at a position past the first)."""

    @property
    def __mro__(cls) -> tuple[_Named, _Named]:  # what findClass reads; Python itself uses the type's own MRO
        return _STAND_IN_MRO


_STAND_IN_MRO = (_Named(""), _Named("<class 'pythonfmu.Fmi2Slave'>"))


class _EntryStandIn(metaclass=_StandInType):
    """What an FMU's entry script binds as M when pythonfmu 0.7.0 runs it again at an fmi2Instantiate
    (fmu_build/build.py); findClass then takes M, the model class, from the module. It keeps what it made of
    every class the run bound: the list of its __mro__ attribute, a bytes copy of each entry's repr (and the
    repr, unless the entry gives the same text each time) and of the name. Here that is a list of two and one
    bytes of 29 characters an instantiation: CPython makes no new bytes for an empty text or a one-character
    name (a model class's __mro__ is eight classes, its name longer)."""


def entry_class() -> type:
    """The stand-in an entry script binds when pythonfmu runs it again (see :class:`_EntryStandIn`)."""
    return _EntryStandIn


class HsiSlave(HsiModel, _PythonFmuSlave):
    """An hsi-cosim FMU as an FMI 2.0 co-simulation slave (see components.fmus.model_base.HsiModel)."""

    DOUBLE_RELEASE_ON_ERROR = _FAULTY_RELEASE
    FMI_VERSION = 2

    def __init__(self, **kwargs: Any) -> None:
        # pythonfmu 0.7.0 puts the resources folder first on sys.path at every fmi2Instantiate: the same path
        # again, which would lengthen every later import's search by one entry per instance ever made; its
        # text, made for the insert, keeps a reference pythonfmu never releases (PyList_Insert takes its own)
        if _FAULTY_RELEASE and sys.path and sys.path[0] in sys.path[1:]:
            repeated = sys.path.pop(0)
            if sys.getrefcount(repeated) == 3:  # this name's, the call's and the one pythonfmu never released
                ctypes.pythonapi.Py_DecRef(ctypes.py_object(repeated))
        super().__init__(**kwargs)

    # ---- modelDescription ------------------------------------------------------------
    def to_xml(self, model_options: dict[str, str] | None = None) -> Element:
        root = Element("fmiModelDescription", dict(
            fmiVersion="2.0", modelName=self.modelName, guid=f"{{{uuid.uuid4()}}}",
            description=self.model_description, author=self.author, license=self.license,
            generationTool="hsi-cosim fmu_build (pythonfmu)",
            generationDateAndTime=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            variableNamingConvention="structured", numberOfEventIndicators="0"))
        SubElement(root, "CoSimulation", dict(
            modelIdentifier=self.modelName, needsExecutionTool="false",
            canHandleVariableCommunicationStepSize="true",
            canInterpolateInputs="true" if self.INTERPOLATES_INPUTS else "false",
            maxOutputDerivativeOrder=str(self.OUTPUT_DERIVATIVE_ORDER),
            canBeInstantiatedOnlyOncePerProcess="false", canNotUseMemoryManagementFunctions="true",
            canGetAndSetFMUstate="true", canSerializeFMUstate="true"))
        self._common_xml(root)
        variables = SubElement(root, "ModelVariables")
        index: dict[str, list[int]] = {}  # 1-based positions of each variable's scalars
        position = 0
        for var in self._vars:
            index[var.name] = []
            value = getattr(self, var.name)
            for k, element in enumerate(var.elements):
                position += 1
                index[var.name].append(position)
                attrs = dict(name=element, valueReference=str(self._vr_base[var.name] + k),
                             description=var.element_description(k))
                attrs.update(self._attributes(var))
                typed: dict[str, str] = {}
                if var.causality in ("parameter", "local", "input"):
                    start = value if var.size is None else value[k]
                    typed["start"] = fmt(start) if var.type == "Real" else str(start)
                if var.unit:
                    typed["unit"] = var.unit
                if var.min is not None:
                    typed["min"] = fmt(var.min)
                if var.file:
                    typed["declaredType"] = FILE_TYPE
                sv = SubElement(variables, "ScalarVariable", attrs)
                SubElement(sv, var.type, typed)
        structure = SubElement(root, "ModelStructure")
        outputs, initial = self._unknowns()
        for tag, unknowns in (("Outputs", outputs), ("InitialUnknowns", initial)):
            if not unknowns:
                continue
            node = SubElement(structure, tag)
            for var, deps in unknowns:
                for k, i in enumerate(index[var.name]):
                    attrs = {"index": str(i)}
                    if deps is not None:  # else: every known (the attribute left out)
                        scalars = sorted(j for name, e in deps[k] for j in (index[name] if e is None
                                                                            else [index[name][e]]))
                        attrs["dependencies"] = " ".join(map(str, scalars))
                    SubElement(node, "Unknown", attrs)
        return root

    # ---- FMI calls (valueReferences of scalars) ----------------------------------------
    def _real_plan(self, vrs: list[int], setting: bool) -> Plan:
        return self._plan(vrs, "Real")

    def get_real(self, vrs: list[int]) -> list[float]:
        try:
            last = self._last_get  # a host repeats its last list (every master does): its plan at once
            if last[0] != vrs:
                last = self._last_get = (list(vrs), self._plan(vrs, "Real"))
            return self._get_reals(last[1])
        except Exception:
            _balance_release(self)
            raise

    def set_real(self, vrs: list[int], values: list[float]) -> None:
        try:
            last = self._last_set
            if last[0] != vrs:
                last = self._last_set = (list(vrs), self._plan(vrs, "Real"))
            self._set_reals(last[1], values)
        except Exception:
            _balance_release(self)
            raise

    @fmi_call
    def get_integer(self, vrs: list[int]) -> list[int]:
        return self._get_others(self._plan(vrs, "Integer"))

    @fmi_call
    def set_integer(self, vrs: list[int], values: list[int]) -> None:
        self._set_others(self._plan(vrs, "Integer"), values)

    @fmi_call
    def get_string(self, vrs: list[int]) -> list[str]:
        return self._get_others(self._plan(vrs, "String"))

    @fmi_call
    def set_string(self, vrs: list[int], values: list[str]) -> None:
        self._set_others(self._plan(vrs, "String"), values)


__all__ = ["HsiSlave", "ParameterError", "Status", "Var", "all_finite", "positive", "require", "robot_labels"]
