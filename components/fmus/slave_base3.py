"""The FMI 3.0 slave class of the hsi-cosim FMUs: :class:`HsiModel` on pythonfmu3's Fmi3Slave.

The same declarations as FMI 2.0 (``slave_base``), written the FMI 3.0 way:

- a vector is one array variable (``q_r`` of dimension rn, ``<Dimension start="16"/>``)
  with one valueReference; a getFloat64/setFloat64 of it moves all its elements;
- valueReferences are unique across types: 0 is the independent variable ``time``
  (FMI 3.0 requires one), then the declared variables in order;
- Integer constants are Int32, Real variables Float64; a String start value is a
  ``<Start value=.../>`` element;
- ModelStructure lists dependencies per variable (by valueReference).

``fmu_build`` builds an FMI 3.0 FMU from an FMU script by pointing its imports
of ``slave_base`` here (``hsi-cosim build --fmi-version 3``).
"""
from __future__ import annotations

import datetime
import uuid
from typing import Any
from xml.etree.ElementTree import Element, SubElement

import pythonfmu3
from pythonfmu3 import Fmi3Slave as _PythonFmu3Slave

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

_TYPES = {"Real": "Float64", "Integer": "Int32", "String": "String"}


class HsiSlave(HsiModel, _PythonFmu3Slave):
    """An hsi-cosim FMU as an FMI 3.0 co-simulation slave (see components.fmus.model_base.HsiModel)."""

    # its PySlaveInstance has the same cleanPyObject (components/fmus/pythonfmu_contract.py)
    DOUBLE_RELEASE_ON_ERROR = pythonfmu3.__version__ == RELEASES[3][1]
    FMI_VERSION = 3

    @classmethod
    def declared(cls, structure: dict[str, int]) -> list[Var]:
        return [Var("time", "independent", "Simulation time", "s"), *cls.interface(structure)]

    def __init__(self, **kwargs: Any) -> None:
        super().__init__(**kwargs)
        self._vr3 = {var.name: vr for vr, var in enumerate(self._vars)}

    # ---- modelDescription ------------------------------------------------------------
    def to_xml(self, model_options: dict[str, str] | None = None) -> Element:
        root = Element("fmiModelDescription", dict(
            fmiVersion="3.0", modelName=self.modelName, instantiationToken=f"{{{uuid.uuid4()}}}",
            description=self.model_description, author=self.author, license=self.license,
            generationTool="hsi-cosim fmu_build (pythonfmu3)",
            generationDateAndTime=datetime.datetime.now(datetime.timezone.utc).isoformat(timespec="seconds"),
            variableNamingConvention="structured"))
        SubElement(root, "CoSimulation", dict(
            modelIdentifier=self.modelName, needsExecutionTool="false",
            canBeInstantiatedOnlyOncePerProcess="false", canGetAndSetFMUState="true", canSerializeFMUState="true",
            canHandleVariableCommunicationStepSize="true", providesIntermediateUpdate="false",
            canReturnEarlyAfterIntermediateUpdate="false", hasEventMode="false"))
        self._common_xml(root)
        variables = SubElement(root, "ModelVariables")
        for var in self._vars:
            attrs = dict(name=var.name, valueReference=str(self._vr3[var.name]), description=var.description)
            attrs.update(self._attributes(var))
            start = None
            if var.causality in ("parameter", "local", "input"):
                value = getattr(self, var.name)
                if var.type == "Real":
                    start = fmt(value) if var.size is None else " ".join(fmt(x) for x in value.tolist())
                else:
                    start = str(value)
                if var.type != "String":
                    attrs["start"] = start
            if var.unit:
                attrs["unit"] = var.unit
            if var.min is not None:
                attrs["min"] = fmt(var.min)
            if var.file:
                attrs["declaredType"] = FILE_TYPE
            node = SubElement(variables, _TYPES[var.type], attrs)
            if var.size is not None:
                SubElement(node, "Dimension", start=str(var.size))
            if var.type == "String" and start is not None:
                SubElement(node, "Start", value=start)
        structure = SubElement(root, "ModelStructure")
        outputs, initial = self._unknowns()
        for tag, var, deps in [("Output", *o) for o in outputs] + [("InitialUnknown", *u) for u in initial]:
            attrs = {"valueReference": str(self._vr3[var.name])}
            if deps is not None:  # FMI 3.0 lists whole variables: the union over the elements
                attrs["dependencies"] = " ".join(map(str, sorted({self._vr3[name] for d in deps for name, _ in d})))
            SubElement(structure, tag, attrs)
        return root

    # ---- FMI calls (valueReferences of whole variables) --------------------------------
    def _plan3(self, vrs: list[int], kind: str) -> Plan:
        """The plan of an FMI 3.0 valueReference list: each variable's elements, in the FMI 2.0 numbering."""
        key = (3, kind, *vrs)
        plan = self._plans.get(key)
        if plan is None:
            elements: list[int] = []
            for vr in vrs:
                var = self._vars[vr] if 0 <= vr < len(self._vars) else None
                if var is None or var.type != kind:
                    raise KeyError(f"{self.instance_name}: no {_TYPES[kind]} variable with valueReference {vr}")
                first = self._vr_base[var.name]
                elements.extend(range(first, first + len(var.elements)))
            plan = self._plans[key] = self._make_plan(elements, kind)
        return plan

    def _real_plan(self, vrs: list[int], setting: bool) -> Plan:
        plan = self._plan3(vrs, "Real")
        if setting and any(name == "time" for name, _, _ in plan.runs):
            raise KeyError(f"{self.instance_name}: time is the independent variable; it cannot be set")
        return plan

    def get_float64(self, vrs: list[int]) -> list[float]:
        try:
            last = self._last_get
            if last[0] != vrs:
                last = self._last_get = (list(vrs), self._plan3(vrs, "Real"))
            return self._get_reals(last[1])
        except Exception:
            _balance_release(self)
            raise

    def set_float64(self, vrs: list[int], values: list[float]) -> None:
        try:
            last = self._last_set
            if last[0] != vrs:
                last = self._last_set = (list(vrs), self._real_plan(vrs, True))
            self._set_reals(last[1], values)
        except Exception:
            _balance_release(self)
            raise

    @fmi_call
    def get_int32(self, vrs: list[int]) -> list[int]:
        return self._get_others(self._plan3(vrs, "Integer"))

    @fmi_call
    def set_int32(self, vrs: list[int], values: list[int]) -> None:
        self._set_others(self._plan3(vrs, "Integer"), values)

    @fmi_call
    def get_string(self, vrs: list[int]) -> list[str]:
        return self._get_others(self._plan3(vrs, "String"))

    @fmi_call
    def set_string(self, vrs: list[int], values: list[str]) -> None:
        self._set_others(self._plan3(vrs, "String"), values)


__all__ = ["HsiSlave", "ParameterError", "Status", "Var", "all_finite", "positive", "require", "robot_labels"]
