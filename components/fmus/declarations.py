"""What an FMU author declares and checks with: :class:`Var`, units, status codes, parameter checks.

One declaration per FMU, a list of :class:`Var`, is the single source of truth for the
modelDescription and for the class docstring's interface table (``description``).
"""
from __future__ import annotations

import enum
import math
from dataclasses import dataclass
from typing import Any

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
    "Hz": {"s": -1},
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


# The declared type of a String parameter that names a file (FMI 2.0 SimpleType, FMI 3.0 StringType).
FILE_TYPE = "File"
FILE_TYPE_DESCRIPTION = "The path of a file; a relative path is relative to the scenario (or SSP) that sets it"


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
    it depends on in Initialization Mode (default: depends). init_params: the
    parameters an output depends on in Initialization Mode (default: every
    parameter); where their sizes add up to the output's (or to a whole fraction
    of it, each element repeated), element by element of their concatenation, so
    that a large swarm's q_r[k] is declared to depend on q_r_0[k] (and Theta_r =
    [m per coordinate, c per coordinate] on m and c in turn), not on all of them.
    file: a String parameter that names a file, declared of type FILE_TYPE, so that
    a host resolves a relative path against the scenario that gives it.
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
    init_params: tuple[str, ...] | None = None
    labels: tuple[str, ...] | None = None
    min: float | None = None
    file: bool = False  # a String parameter naming a file: of declared type FILE_TYPE in the modelDescription

    @property
    def length(self) -> int:
        """The number of scalars (len(elements), without making their names)."""
        return 1 if self.size is None else self.size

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


def fmt(x: float) -> str:
    return f"{x:.16g}"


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
