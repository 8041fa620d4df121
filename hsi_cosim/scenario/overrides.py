"""Overrides of a scenario document: the one mechanism behind command-line options and sweep cases.

A key is "experiment.field", "instance.parameter", "instance.structure.key" or
"fmi_version";
a value of None leaves the document as it is. When an override changes
experiment.step and none sets experiment.output_interval, the output interval
becomes the whole multiple of the new step nearest to the old interval, so
that ``--step 0.004`` on a scenario recorded every 0.05 s records every 0.048 s.
The document is validated afterwards like any other.
"""
from __future__ import annotations

from typing import Any

from hsi_cosim.errors import InputError

KEY_FORMS = ("'instance.parameter', 'instance.structure.key', 'experiment.field' (with a known instance) or "
             "'fmi_version'")


def apply(raw: dict[str, Any], overrides: dict[str, Any], source: str) -> dict[str, Any]:
    """Apply ``overrides`` to the scenario document ``raw`` in place (and return it); raises InputError."""
    given = {k: v for k, v in overrides.items() if v is not None}
    for key, value in given.items():
        _set(raw, key, value, source)
    exp = raw.get("experiment")
    if "experiment.step" in given and "experiment.output_interval" not in given and isinstance(exp, dict):
        step, interval = exp.get("step"), exp.get("output_interval")
        if _number(step) and _number(interval) and step > 0:
            exp["output_interval"] = max(1, round(interval / step)) * step
    return raw


def _number(x: Any) -> bool:
    return isinstance(x, (int, float)) and not isinstance(x, bool)


def _set(raw: dict[str, Any], key: str, value: Any, source: str) -> None:
    parts = key.split(".") if isinstance(key, str) else []
    instances = raw.get("instances") if isinstance(raw.get("instances"), dict) else {}
    if key == "fmi_version":
        raw["fmi_version"] = value
    elif len(parts) == 2 and parts[0] == "experiment":
        exp = raw.setdefault("experiment", {})
        if not isinstance(exp, dict):
            raise InputError(source, "experiment", "expected an object")
        exp[parts[1]] = value
    elif len(parts) == 3 and parts[1] == "structure" and isinstance(instances.get(parts[0]), dict):
        instances[parts[0]].setdefault("structure", {})[parts[2]] = value
    elif len(parts) == 2 and isinstance(instances.get(parts[0]), dict):
        instances[parts[0]].setdefault("parameters", {})[parts[1]] = value
    else:
        raise InputError(source, str(key), f"expected {KEY_FORMS}")
