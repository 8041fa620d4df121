"""Scenario files: loading, validation and resolution into a runnable system.

A scenario is JSON (schema: ``schema.json``), or an SSP archive (``ssp_read``).
Overrides (command-line options, sweep cases) are applied to the document
before it is checked, by ``overrides.apply``. Everything is checked
before anything runs, and every problem is reported as one line naming the
file, the path inside it and what was expected (:class:`InputError`):

1. the JSON Schema (unknown keys, wrong types, missing fields);
2. the experiment (stop after start, stop - start a multiple of the step, ...);
3. each instance's FMU (a built-in type, built on demand as FMI 2.0 or, with
   ``fmi_version: 3`` for the scenario or the instance, FMI 3.0; or a .fmu file
   relative to the scenario), its structure, and its parameters against the
   modelDescription (name, causality, type, vector length, ``min``);
4. connections (known instances and variables, output to input, equal widths,
   each input fed once) and recorded signals;
5. ``check_initialization``: each FMU is instantiated alone with its
   parameters and initialized, so that a parameter it refuses is reported
   against the scenario path of that parameter.
"""
from __future__ import annotations

import copy
import json
import math
import re
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

import jsonschema

from components.files import resolve
from hsi_cosim.engine.fmu import archive_problem, interface, open_instance
from hsi_cosim.engine.graph import AlgebraicLoopError, Connection, evaluation_plan
from hsi_cosim.engine.master import Experiment, InstanceSetup
from hsi_cosim.engine.signals import Signal, select
from hsi_cosim.errors import InputError, SimulationError
from hsi_cosim.scenario.jsonfile import read_json
from hsi_cosim.scenario.limits import check_memory, check_record_memory, check_steps
from hsi_cosim.scenario.overrides import apply as apply_overrides
from hsi_cosim.scenario.ssp_read import is_ssp
from hsi_cosim.scenario.ssp_read import load as load_ssp

_SCHEMA = json.loads((Path(__file__).parent / "schema.json").read_text())
# pythonfmu reports the exception's repr: ParameterError("parameter NAME: WHY") in either quotes
_REFUSED = re.compile(r"ParameterError\((?P<q>[\"'])parameter (?P<name>[\w\[\]]+): (?P<why>.*?)(?<!\\)(?P=q)\)")


@dataclass
class Scenario:
    """A validated scenario, resolved to FMU files and scalar variable names."""

    source: str
    name: str
    description: str
    experiment: Experiment
    instances: list[InstanceSetup]
    connections: list[Connection]
    record: list[Signal]
    analysis: dict[str, str] = field(default_factory=dict)
    # the paper's checks that do not apply to this scenario, with the reason (reported, not judged)
    not_applicable: dict[str, str] = field(default_factory=dict)
    fmu_types: dict[str, str] = field(default_factory=dict)
    # how each instance of a built-in type is built: {"structure": {...}, "fmi_version": 2 or 3}
    builds: dict[str, dict[str, Any]] = field(default_factory=dict)
    # what later layers derive from the scenario once (the paper's system): a scenario does not change after
    # loading (overrides make a new one)
    derived: dict[str, Any] = field(default_factory=dict, compare=False, repr=False)

    def setup(self, instance: str) -> InstanceSetup:
        return next(s for s in self.instances if s.name == instance)

    def connection_into(self, target: str) -> Connection | None:
        """The connection that feeds the input ``target`` ("instance.variable"), or None."""
        into = self.derived.get("connection_into")
        if into is None:
            into = self.derived["connection_into"] = {str(c.target): c for c in self.connections}
        return into.get(target)

    def parameter(self, instance: str, name: str) -> Any:
        """A parameter's value as the run uses it: the scenario's, else the FMU's start value."""
        setup = self.setup(instance)
        fmu = setup.interface
        elements = fmu.vectors.get(name, [name])
        values = []
        for element in elements:
            if element in setup.start_values:
                values.append(setup.start_values[element])
            else:
                var = fmu.variables[element]
                values.append(var.start if var.type == "String" else float(var.start))
        return values[0] if len(elements) == 1 and elements[0] == name else values

    def structural(self, instance: str, name: str) -> int:
        """A structural constant of an instance's FMU (robots, dims, ...)."""
        return int(self.setup(instance).interface.variables[name].start)


def _brief(value: Any) -> str:
    text = json.dumps(value) if not isinstance(value, (bytes, bytearray)) else repr(value)
    return text if len(text) <= 40 else text[:37] + "..."


def _schema_error(source: str, error: jsonschema.ValidationError) -> InputError:
    path = ".".join(str(p) for p in error.absolute_path)
    message = error.message
    if error.validator == "additionalProperties":
        allowed = sorted(error.schema.get("properties", {}))
        message += f" (allowed: {', '.join(allowed)})" if allowed else ""
    return InputError(source, path, message)


def load(path: str | Path, overrides: dict[str, Any] | None = None, fmu_dir: str | Path | None = None) -> Scenario:
    """Read, validate and resolve a scenario file (JSON, or an SSP archive or folder); raises InputError.

    ``overrides`` maps "experiment.field", "instance.parameter" or
    "instance.structure.key" to a value (see ``hsi_cosim.scenario.overrides``).
    """
    source = str(path)
    if is_ssp(path):
        raw, base = load_ssp(path)
        return from_dict(raw, source, base, overrides, fmu_dir)
    return from_dict(read_json(path, source), source, Path(path).resolve().parent, overrides, fmu_dir)


def from_dict(raw: dict[str, Any], source: str, base_dir: Path, overrides: dict[str, Any] | None = None,
              fmu_dir: str | Path | None = None) -> Scenario:
    """Validate and resolve a scenario given as a dict (see :func:`load`)."""
    if not isinstance(raw, dict):
        raise InputError(source, "", f"expected a JSON object (a scenario), got {type(raw).__name__} {_brief(raw)}")
    raw = copy.deepcopy(raw)
    if overrides:
        apply_overrides(raw, overrides, source)
    errors = sorted(jsonschema.Draft202012Validator(_SCHEMA).iter_errors(raw), key=lambda e: list(e.absolute_path))
    if errors:
        raise _schema_error(source, errors[0])
    if raw["name"] in (".", "..") or not raw["name"].strip("."):
        raise InputError(source, "name", f"must be a plain file name (it names the results folder), got "
                         f"{raw['name']!r}")
    from fmu_build import FMU_TYPES

    experiment = _experiment(source, raw["experiment"])
    check_memory(source, raw["instances"])
    instances, types, builds = [], {}, {}
    for name, spec in raw["instances"].items():
        fmu_path, fmu_type = _resolve_fmu(source, base_dir, name, spec, fmu_dir, raw.get("fmi_version", 2))
        types[name] = fmu_type
        if fmu_type in FMU_TYPES:
            builds[name] = {"structure": spec.get("structure"),
                            "fmi_version": spec.get("fmi_version", raw.get("fmi_version", 2))}
        instances.append(InstanceSetup(name, fmu_path, _parameters(source, name, fmu_path, spec.get("parameters", {}),
                                                                   base_dir),
                                       _multiple(source, name, spec, experiment)))
    fmus = {s.name: s.interface for s in instances}
    connections = _connections(source, raw["connections"], fmus, raw["experiment"].get("coupling", "hold"))
    record = _record(source, raw.get("record", []), fmus)
    check_record_memory(source, experiment, len(record))
    analysis = raw.get("analysis", {})
    for role, inst in analysis.items():
        if inst not in fmus:
            raise InputError(source, f"analysis.{role}", f"unknown instance {inst!r}")
    try:
        evaluation_plan(list(fmus), connections, {n: f.dependencies for n, f in fmus.items()})
    except AlgebraicLoopError as exc:
        raise InputError(source, "connections", str(exc)) from None
    return Scenario(source, raw["name"], raw.get("description", ""), experiment, instances, connections, record,
                    analysis, raw.get("checks_not_applicable", {}), types, builds)


def _experiment(source: str, spec: dict[str, Any]) -> Experiment:
    for key in ("start_time", "stop_time", "step", "output_interval"):
        if key in spec and not math.isfinite(spec[key]):
            raise InputError(source, f"experiment.{key}", f"must be a finite number, got {spec[key]!r}")
    t0, t1, h = float(spec.get("start_time", 0.0)), float(spec["stop_time"]), float(spec["step"])
    if t1 <= t0:
        raise InputError(source, "experiment.stop_time", f"must be after start_time = {t0:g}, got {t1:g}")
    n = (t1 - t0) / h
    check_steps(source, n, h, t1)
    if abs(n - round(n)) > 1e-6 * max(1.0, n):
        raise InputError(source, "experiment.step", f"stop_time - start_time = {t1 - t0:g} s must be a whole "
                         f"number of steps; {h:g} s gives {n:.4g}")
    interval = float(spec.get("output_interval", h))
    k = interval / h
    if interval < h or abs(k - round(k)) > 1e-6 * k:
        raise InputError(source, "experiment.output_interval",
                         f"must be a whole multiple of the step {h:g} s, got {interval:g}")
    return Experiment(t0, t1, h, spec.get("algorithm", "gauss-seidel"), interval)


def _multiple(source: str, name: str, spec: dict[str, Any], experiment: Experiment) -> int:
    """The instance's communication step in base steps; the run must end on one of its points."""
    m = spec.get("step_multiple", 1)
    if isinstance(m, bool) or not isinstance(m, int) or m < 1:
        raise InputError(source, f"instances.{name}.step_multiple", f"expected a whole number >= 1 (as 2, not 2.0), "
                         f"got {m!r}")
    if experiment.steps % m:
        raise InputError(source, f"instances.{name}.step_multiple", f"the run's {experiment.steps} base steps of "
                         f"{experiment.step:g} s are not a whole number of this instance's steps of {m} base steps")
    return m


def _resolve_fmu(source: str, base_dir: Path, name: str, spec: dict[str, Any],
                 fmu_dir: str | Path | None, fmi_version: int) -> tuple[str, str]:
    from fmu_build import FMU_TYPES, build_fmu, default_fmu_dir

    fmu = spec["fmu"]
    where = f"instances.{name}"
    if fmu in FMU_TYPES:
        try:
            folder = Path(fmu_dir or default_fmu_dir())
        except ValueError as exc:
            raise InputError("$HSI_COSIM_FMU_DIR", "", str(exc)) from None
        try:
            return str(build_fmu(fmu, folder, spec.get("structure"),
                                 fmi_version=spec.get("fmi_version", fmi_version))), fmu
        except ValueError as exc:
            raise InputError(source, f"{where}.structure", str(exc)) from None
        except OSError as exc:
            raise InputError("--fmu-dir (or $HSI_COSIM_FMU_DIR)", str(folder),
                             f"cannot hold the built FMUs: {exc.strerror or exc}") from None
    for key in ("structure", "fmi_version"):
        if key in spec:
            raise InputError(source, f"{where}.{key}", f"only built-in FMU types ({', '.join(FMU_TYPES)}) take "
                             f"a {key.replace('_', ' ')}; an FMU file has its {key.replace('_', ' ')} fixed")
    path = (base_dir / fmu).resolve()
    if not fmu.endswith(".fmu") or not path.is_file():
        raise InputError(source, f"{where}.fmu", f"expected a built-in FMU type ({', '.join(FMU_TYPES)}) or an "
                         f"existing .fmu file, got {fmu!r}")
    problem = archive_problem(path)
    if problem:
        raise InputError(source, f"{where}.fmu", f"{Path(fmu).name}: {problem}")
    try:
        md = interface(path).model_description
    except Exception as exc:  # any unreadable FMU is bad input
        raise InputError(source, f"{where}.fmu", f"cannot read {Path(fmu).name}: {exc}") from None
    if md.coSimulation is None:
        raise InputError(source, f"{where}.fmu", "the FMU does not support co-simulation")
    return str(path), md.coSimulation.modelIdentifier


def _parameters(source: str, inst: str, path: str, params: dict[str, Any], base_dir: Path) -> dict[str, float | str]:
    """Scalar start values from the scenario's parameter entries (vector values expand); a relative path given to
    a parameter that names a file (declared type File) is made absolute against the scenario's folder."""
    fmu = interface(path)
    vars_, vecs = fmu.variables, fmu.vectors
    out: dict[str, float | str] = {}
    for key, value in params.items():
        where = f"instances.{inst}.parameters.{key}"
        if key in vecs and vecs[key] != [key]:
            elements = vecs[key]
            if isinstance(value, list):
                if len(value) != len(elements):
                    raise InputError(source, where, f"{key} has {len(elements)} elements, got {len(value)} values")
                values = list(value)
            else:
                values = [value] * len(elements)  # a number sets every element
        elif key in vars_:
            elements, values = [key], [value]
        else:
            try:
                elements = [sig.variable for sig in select(f"{inst}.{key}", {inst: vecs})]
            except ValueError as exc:
                raise InputError(source, where, str(exc)) from None
            values = value if isinstance(value, list) else [value] * len(elements)
            if len(values) != len(elements):
                raise InputError(source, where, f"{key} has {len(elements)} elements, got {len(values)} values")
        for element, v in zip(elements, values):
            var = vars_[element]
            if var.causality not in ("parameter", "input"):
                raise InputError(source, where, f"{element} has causality {var.causality!r}; only parameters "
                                 "and inputs take values")
            if var.type == "String":
                if not isinstance(v, str):
                    raise InputError(source, where, f"{element} is a String; expected a string, got {v!r}")
                out[element] = str(resolve(v, base_dir).resolve()) if var.file and v else v
                continue
            if isinstance(v, (str, bool)) or not isinstance(v, (int, float)):
                raise InputError(source, where, f"{element} is {var.type}; expected a number, got {v!r}")
            if not math.isfinite(v):
                raise InputError(source, where, f"{element} must be finite")
            low = var.min
            if low is not None and v < float(low):
                raise InputError(source, where, f"{element} must be >= {float(low):g}, got {v:g}")
            out[element] = float(v)
    return out


def _signals(source: str, where: str, text: str, fmus: dict[str, Any]) -> list[Signal]:
    try:
        return select(text, {n: f.vectors for n, f in fmus.items()})
    except ValueError as exc:
        raise InputError(source, where, str(exc)) from None


def _connections(source: str, items: list[list[Any]], fmus: dict[str, Any], coupling: str) -> list[Connection]:
    """The scalar connections; each follows its own coupling order (a third element {"coupling": ...}), else
    the experiment's."""
    out: list[Connection] = []
    fed: dict[Signal, Signal] = {}
    for k, item in enumerate(items):
        src_text, dst_text = item[:2]
        order = item[2].get("coupling", coupling) if len(item) > 2 else coupling
        where = f"connections.{k}"
        sources = _signals(source, where, src_text, fmus)
        targets = _signals(source, where, dst_text, fmus)
        if len(sources) != len(targets):
            raise InputError(source, where, f"{src_text} has width {len(sources)} but {dst_text} has width "
                             f"{len(targets)}")
        for a, b in zip(sources, targets):
            va, vb = fmus[a.instance].variables[a.variable], fmus[b.instance].variables[b.variable]
            if va.causality != "output":
                raise InputError(source, where, f"{a} is not an output (causality {va.causality!r})")
            if vb.causality != "input":
                raise InputError(source, where, f"{b} is not an input (causality {vb.causality!r})")
            if va.type != "Real" or vb.type != "Real":
                raise InputError(source, where, "only Real variables can be connected")
            if b in fed:
                raise InputError(source, where, f"{b} is already fed by {fed[b]}")
            fed[b] = a
            out.append(Connection(a, b, order))
    return out


def _record(source: str, items: list[str], fmus: dict[str, Any]) -> list[Signal]:
    out: dict[Signal, None] = {}  # in order, each once (a set's lookup: 1024 robots record 6,000 signals)
    for k, text in enumerate(items):
        for sig in _signals(source, f"record.{k}", text, fmus):
            if fmus[sig.instance].variables[sig.variable].causality != "output":
                raise InputError(source, f"record.{k}", f"{sig} is not an output")
            out.setdefault(sig)
    return list(out)


def check_initialization(scenario: Scenario) -> None:
    """Instantiate and initialize each FMU alone with its parameters; a refusal is an InputError."""
    exp = scenario.experiment
    for setup in scenario.instances:
        inst = open_instance(setup.name, setup.path)
        try:
            inst.instantiate(exp.start_time, exp.stop_time)
            inst.set_start_values(setup.start_values)
            inst.enter_initialization()
            inst.exit_initialization()
        except SimulationError as exc:
            match = _REFUSED.search(exc.cause)
            if match:
                name = match["name"].split("[")[0]
                why = match["why"].replace("\\'", "'").replace('\\"', '"').strip()
                raise InputError(scenario.source, f"instances.{setup.name}.parameters.{name}",
                                 f"refused by the FMU: {why}") from None
            raise InputError(scenario.source, f"instances.{setup.name}", exc.cause) from None
        finally:
            inst.close()
