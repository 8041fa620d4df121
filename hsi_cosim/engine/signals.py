"""Signals: one scalar variable of one instance, and the vector shorthand that selects them.

A :class:`Signal` is the one name of a scalar variable of an instance
everywhere in hsi-cosim: connections, recorded columns ("instance.variable",
the results.csv header), observers and metrics. Scenario files may use a
shorthand that :func:`select` expands once, when the scenario is loaded:
"master_arm.X_l" stands for every element X_l[1] .. X_l[k]; "delay.u[1:3]" for
u[1], u[2], u[3] (1-based, inclusive); "delay.u[4]" and scalars stand for
themselves.
"""
from __future__ import annotations

import difflib
import re
from dataclasses import dataclass

_NAME = re.compile(r"^(?P<inst>[A-Za-z_]\w*)\.(?P<var>[A-Za-z_][\w.]*(\[\d+\])?)$")
_SHORTHAND = re.compile(r"^(?P<inst>[A-Za-z_]\w*)\.(?P<var>[A-Za-z_][\w.]*)(\[(?P<a>\d+)(:(?P<b>\d+))?\])?$")
_ELEMENT = re.compile(r"^(?P<base>.+)\[(?P<index>\d+)\]$")


@dataclass(frozen=True)
class Signal:
    """The scalar variable ``variable`` (e.g. "X_l[2]" or "T") of the instance ``instance``."""

    instance: str
    variable: str

    def __str__(self) -> str:
        return f"{self.instance}.{self.variable}"

    @property
    def base(self) -> str:
        """The vector the variable belongs to ("X_l" for "X_l[2]"), or the scalar's own name."""
        return split_element(self.variable)[0]

    @property
    def index(self) -> int | None:
        """The 1-based element index ("X_l[2]": 2), or None for a scalar."""
        return split_element(self.variable)[1]

    @classmethod
    def parse(cls, text: str) -> Signal:
        """A Signal from its name "instance.variable"; raises ValueError."""
        match = _NAME.match(text) if isinstance(text, str) else None
        if not match:
            raise ValueError(f"{text!r} is not a signal name 'instance.variable'")
        return cls(match["inst"], match["var"])


def split_element(name: str) -> tuple[str, int | None]:
    """("X_l", 2) for "X_l[2]"; (name, None) for a scalar."""
    match = _ELEMENT.match(name)
    return (match["base"], int(match["index"])) if match else (name, None)


def select(text: str, vectors: dict[str, dict[str, list[str]]]) -> list[Signal]:
    """The signals a shorthand "inst.var", "inst.var[i]" or "inst.var[i:j]" stands for.

    ``vectors`` gives, per instance, the element names of each variable (see
    FmuInterface.vectors). Raises ValueError naming what exists.
    """
    match = _SHORTHAND.match(text.strip()) if isinstance(text, str) else None
    if not match:
        raise ValueError(f"{text!r} is not a signal 'instance.variable', 'instance.variable[i]' "
                         "or 'instance.variable[i:j]'")
    inst, var, a, b = match["inst"], match["var"], match["a"], match["b"]
    if inst not in vectors:
        raise ValueError(f"unknown instance {inst!r} (instances: {', '.join(vectors)})")
    first = int(a) if a else None
    last = int(b) if b else first
    return [Signal(inst, name) for name in _elements(inst, var, first, last, vectors[inst])]


def _elements(inst: str, var: str, first: int | None, last: int | None, vectors: dict[str, list[str]]) -> list[str]:
    elements = vectors.get(var)
    if elements is None:
        if var in {e for names in vectors.values() for e in names}:
            return [var]
        close = [v for v in vectors if v.startswith(var)][:3] or difflib.get_close_matches(var, list(vectors), n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise ValueError(f"instance {inst!r} has no variable {var!r}{hint}")
    if first is None:
        return list(elements)
    if elements == [var]:
        raise ValueError(f"{inst}.{var} is a scalar; it takes no index")
    if not 1 <= first <= last <= len(elements):
        shown = f"{var}[{first}]" if first == last else f"{var}[{first}:{last}]"
        raise ValueError(f"{inst}.{shown} is out of range: {var} has elements 1..{len(elements)}")
    return elements[first - 1:last]
