"""Human operator as a spring-damper towards a scheduled target (Sec. V).

F_l = K (X_d(t) - X_l) - B dX_l, where X_d(t) is the target of the latest
segment started at or before t, and F_l = 0 before the first segment (free
motion). A schedule is written "t0: x, y, z; t1: x, y, z; ...".
"""
from __future__ import annotations

from dataclasses import dataclass

import numpy as np


def parse_schedule(text: str, m: int = 3) -> list[tuple[float, np.ndarray]]:
    """Parse "t: x, y, z; ..." into time-ordered (start time, target) segments."""
    segments: list[tuple[float, np.ndarray]] = []
    for part in filter(None, (p.strip() for p in text.split(";"))):
        head, sep, tail = part.partition(":")
        try:
            if not sep:
                raise ValueError
            t = float(head)
            target = np.array([float(x) for x in tail.replace(",", " ").split()])
        except ValueError:
            raise ValueError(f"segment {part!r} is not 'start_time: x, y, z'") from None
        if target.size != m or not np.all(np.isfinite(target)) or not np.isfinite(t):
            raise ValueError(f"segment {part!r} needs a finite start time and {m} finite target values")
        if segments and t <= segments[-1][0]:
            raise ValueError(f"segment start times must increase ({t} after {segments[-1][0]})")
        segments.append((t, target))
    return segments


def format_schedule(segments: list[tuple[float, list[float]]]) -> str:
    """Inverse of parse_schedule."""
    return "; ".join(f"{t:g}: " + ", ".join(f"{x:g}" for x in target) for t, target in segments)


@dataclass
class HumanOperator:
    """Spring-damper human with stiffness K and damping B."""

    K: float
    B: float
    segments: list[tuple[float, np.ndarray]]

    def target(self, t: float) -> np.ndarray | None:
        """X_d(t), or None during free motion."""
        current = None
        for start, target in self.segments:
            if t + 1e-12 * max(1.0, abs(t)) >= start:
                current = target
            else:
                break
        return current

    def force(self, t: float, X_l: np.ndarray, dX_l: np.ndarray) -> np.ndarray:
        """F_l(t)."""
        X_d = self.target(t)
        if X_d is None:
            return np.zeros_like(X_l)
        return self.K * (X_d - X_l) - self.B * dX_l
