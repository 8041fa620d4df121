"""Signal names "instance.variable" with vector shorthand.

"master_arm.X_l" stands for every element X_l[1] .. X_l[k]; "delay.u[1:3]" for
u[1], u[2], u[3] (1-based, inclusive); "delay.u[4]" and scalars stand for
themselves.
"""
from __future__ import annotations

import difflib
import re
from dataclasses import dataclass

_SIGNAL = re.compile(r"^(?P<inst>[A-Za-z_][\w]*)\.(?P<var>[A-Za-z_][\w.]*)(\[(?P<a>\d+)(:(?P<b>\d+))?\])?$")


@dataclass(frozen=True)
class Signal:
    instance: str
    variable: str
    first: int | None = None  # 1-based, inclusive
    last: int | None = None

    def __str__(self) -> str:
        if self.first is None:
            return f"{self.instance}.{self.variable}"
        if self.last == self.first:
            return f"{self.instance}.{self.variable}[{self.first}]"
        return f"{self.instance}.{self.variable}[{self.first}:{self.last}]"


def parse_signal(text: str) -> Signal:
    """Parse "inst.var", "inst.var[i]" or "inst.var[i:j]"; raises ValueError."""
    match = _SIGNAL.match(text.strip()) if isinstance(text, str) else None
    if not match:
        raise ValueError(f"{text!r} is not a signal 'instance.variable', 'instance.variable[i]' "
                         "or 'instance.variable[i:j]'")
    a, b = match["a"], match["b"]
    first = int(a) if a else None
    last = int(b) if b else first
    return Signal(match["inst"], match["var"], first, last)


def expand(signal: Signal, vectors: dict[str, list[str]]) -> list[str]:
    """Scalar variable names of a signal; raises ValueError naming what exists."""
    elements = vectors.get(signal.variable)
    if elements is None:
        if signal.variable in {e for names in vectors.values() for e in names}:
            return [signal.variable]
        close = [v for v in vectors if v.startswith(signal.variable)][:3] or \
            difflib.get_close_matches(signal.variable, list(vectors), n=3)
        hint = f"; did you mean {', '.join(close)}?" if close else ""
        raise ValueError(f"instance {signal.instance!r} has no variable {signal.variable!r}{hint}")
    if signal.first is None:
        return list(elements)
    if elements == [signal.variable]:
        raise ValueError(f"{signal.instance}.{signal.variable} is a scalar; it takes no index")
    if not 1 <= signal.first <= signal.last <= len(elements):
        raise ValueError(f"{signal} is out of range: {signal.variable} has elements 1..{len(elements)}")
    return elements[signal.first - 1:signal.last]
