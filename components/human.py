"""Human operator as a spring-damper towards a scheduled target (Sec. V), or a recorded force.

F_l = K (X_d(t) - X_l) - B dX_l, where X_d(t) is the target of the latest
segment started at or before t, and F_l = 0 before the first segment (free
motion). A schedule is written "t0: x, y, z; t1: x, y, z; ...". A recorded
operator plays a force table back instead (``read_force_table``): an operator
who does not answer what the arm does.
"""
from __future__ import annotations

import bisect
import math
from dataclasses import dataclass

import numpy as np

from components import files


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


def read_force_table(path: str) -> tuple[np.ndarray, np.ndarray]:
    """(times, forces n x 3) of a CSV of time and three force columns (a live run's operator.csv, say): lines
    whose first field is not a number (a header) are skipped; times must increase. ValueError naming the line."""
    try:
        text = files.read_text(path, "table")
    except files.FileRefused as exc:
        raise ValueError(str(exc)) from None
    rows = []
    for k, line in enumerate(text.splitlines(), start=1):
        fields = [f.strip() for f in line.split(",")]
        try:
            first = float(fields[0])
        except ValueError:
            continue  # a header, or a blank line
        try:
            row = [first, *map(float, fields[1:])]
        except ValueError:
            raise ValueError(f"{path}: line {k}: expected numbers") from None
        if len(row) != 4 or not all(map(math.isfinite, row)):
            raise ValueError(f"{path}: line {k}: expected a time and three finite forces")
        if rows and row[0] <= rows[-1][0]:
            raise ValueError(f"{path}: line {k}: times must increase")
        rows.append(row)
    if not rows:
        raise ValueError(f"{path}: no rows of a time and three forces")
    table = np.array(rows)
    return table[:, 0], table[:, 1:]


def format_schedule(segments: list[tuple[float, list[float]]]) -> str:
    """Inverse of parse_schedule."""
    return "; ".join(f"{t:g}: " + ", ".join(f"{x:g}" for x in target) for t, target in segments)


@dataclass
class HumanOperator:
    """Spring-damper human with stiffness K and damping B, optionally non-passive.

    F_l = K (X_d(t) - X_l) - B dX_l + B_neg dX_l + F_ext sin(2 pi f_ext t)   (F_ext constant if f_ext = 0)

    B_neg >= 0 is negative damping (it feeds the arm's own motion back as a pushing force)
    and F_ext a force independent of the arm's motion: both inject energy, so the
    operator is not passive in the sense of (18) and Corollary 3.2 no longer applies.
    Like the spring-damper they act while the human holds the arm (from the first
    segment on; F_l = 0 in free motion). With B_neg = 0 and F_ext = 0 (the paper's
    operator) the terms are not evaluated. With a force ``table`` (times, forces)
    F_l(t) is the table's, linear in between and held outside it, whatever the arm
    does: a recorded operator.
    """

    K: float
    B: float
    segments: list[tuple[float, np.ndarray]]
    B_neg: float = 0.0
    F_ext: tuple[float, ...] = (0.0, 0.0, 0.0)
    f_ext: float = 0.0
    table: tuple[np.ndarray, np.ndarray] | None = None

    def __post_init__(self) -> None:
        self._starts = [start for start, _ in self.segments]
        self._targets = [target.tolist() for _, target in self.segments]
        self._F_ext = [float(x) for x in self.F_ext]
        self.passive = self.B_neg == 0.0 and not any(self._F_ext)
        eye = np.eye(len(self._F_ext))
        # rate_into's d/dt of the spring and the damper, per target source (schedule, input): [-K, B_neg - B, 0 or K]
        self._rate_map = tuple(np.hstack([-self.K * eye, (self.B_neg - self.B) * eye, t * self.K * eye])
                               for t in (0.0, 1.0))
        if self.table is not None:
            times, forces = self.table
            self._table = (times.tolist(), forces.tolist())

    def _segment(self, t: float) -> int:
        """Index of the latest segment started at or before t, -1 during free motion."""
        return bisect.bisect_right(self._starts, t + 1e-12 * max(1.0, abs(t))) - 1

    def target(self, t: float) -> np.ndarray | None:
        """X_d(t), or None during free motion."""
        i = self._segment(t)
        return None if i < 0 else self.segments[i][1]

    def _recorded(self, t: float) -> list[float]:
        """The table's force at t: linear between rows, held outside (np.interp's rule; a bisection here,
        since np.interp would convert the whole table at every call)."""
        times, rows = self._table
        i = bisect.bisect_right(times, t)
        if i == 0 or i == len(times):
            return rows[i - 1] if i else rows[0]
        w = (t - times[i - 1]) / (times[i] - times[i - 1])
        return [a + w * (b - a) for a, b in zip(rows[i - 1], rows[i])]

    def _recorded_rate(self, t: float) -> list[float]:
        """The table's slope at t (from the right: a row's time starts its segment); 0 outside the table."""
        times, rows = self._table
        i = bisect.bisect_right(times, t)
        if i == 0 or i == len(times):
            return [0.0] * len(rows[0])
        dt = times[i] - times[i - 1]
        return [(b - a) / dt for a, b in zip(rows[i - 1], rows[i])]

    def rate_into(self, out: np.ndarray, t: float, rates: np.ndarray, target: bool = False) -> None:
        """dF_l/dt at t written into ``out``, for inputs moving at ``rates`` = [dX_l/dt, d(dX_l)/dt, dX_d/dt]
        (3 m; zeros: held).

        dF_l/dt = K (dX_d/dt - dX_l/dt) + (B_neg - B) d(dX_l)/dt + 2 pi f_ext F_ext cos(2 pi f_ext t): the
        derivative of force_into's F_l between the schedule's switches (X_d is constant on a segment; with
        ``target``, X_d is the input, moving at dX_d/dt); 0 in free motion; a table's slope. The first two
        terms are one product with the rates (half the cost of these 9 products in scalar arithmetic).
        """
        if self.table is not None:
            out[:] = self._recorded_rate(t)
        elif not target and self._segment(t) < 0:  # free motion
            out[:] = 0.0
        else:
            np.dot(self._rate_map[target], rates, out=out)
            if self.f_ext and any(self._F_ext):
                w = 2.0 * math.pi * self.f_ext
                out += [w * math.cos(w * t) * e for e in self._F_ext]

    def force(self, t: float, X_l: np.ndarray, dX_l: np.ndarray, segment_time: float | None = None) -> np.ndarray:
        """F_l(t); ``segment_time``: the time whose schedule segment applies (default t; an integrator's stages
        take the step's start, the left limit at a switch that ends the step)."""
        out = np.empty(len(X_l))
        self.force_into(out, t, X_l, dX_l, segment_time=segment_time)
        return out

    def force_into(self, out: np.ndarray, t: float, X_l: np.ndarray, dX_l: np.ndarray,
                   target: np.ndarray | None = None, segment_time: float | None = None) -> None:
        """F_l(t) written into ``out``, in scalar arithmetic (3 elements: cheaper than numpy's, same rounding).

        ``target``: X_d given from outside (the live view's mouse) instead of the schedule's.
        """
        if self.table is not None:  # recorded: the table's force, whatever the arm does
            out[:] = self._recorded(t)
            return
        K, B = self.K, self.B
        x, v = X_l.tolist(), dX_l.tolist()
        if target is not None:
            X_d = target.tolist()
        else:
            i = self._segment(t if segment_time is None else segment_time)
            if i < 0:
                out[:] = 0.0
                return
            X_d = self._targets[i]
        F = [K * (xd - xj) - B * vj for xd, xj, vj in zip(X_d, x, v)]
        if not self.passive:
            wave = math.sin(2.0 * math.pi * self.f_ext * t) if self.f_ext else 1.0
            F = [Fj + self.B_neg * vj + Ej * wave for Fj, vj, Ej in zip(F, v, self._F_ext)]
        out[:] = F
