"""Pacing a run to the wall clock (``hsi-cosim live``): an observer that waits for each point's deadline.

The point at simulated time t is due at wall0 + (t - t0) / rtf, wall0 being the
wall-clock time of the first point (after initialization). Deadlines come from
that start, not from accumulated sleeps, so pacing does not drift. Ahead of a
deadline the pacer sleeps, then spins the last SPIN seconds (a sleep overshoots
by tens of microseconds); behind it, the point is a deadline miss, and its
lateness (wall time after the deadline when the step's work was done) is
recorded. The first time a point is later than BEHIND communication steps of
wall time (a hiccup of the machine stays below that; a machine that cannot keep
up falls further behind every step and crosses it soon) the pacer says so at
once and keeps going, or asks the master to end the run there if asked to.
"""
from __future__ import annotations

import sys
import time
from collections.abc import Callable
from typing import TextIO

import numpy as np

from hsi_cosim.engine.master import RunView
from hsi_cosim.errors import SimulationError

SPIN = 0.0005  # s: the end of a wait is busy, so that a deadline is met to a few microseconds
BEHIND = 10  # communication steps of lateness that mean the machine cannot keep up


class Pacer:
    """Holds each communication point back until its wall-clock deadline; counts the points that come late.

    ``clock`` and ``sleep`` are the wall clock and its wait (time.perf_counter and time.sleep); a test gives
    a simulated clock, so that deadlines, misses and lateness can be checked to the digit.
    """

    def __init__(self, rtf: float = 1.0, stop_if_late: bool = False, status: TextIO | None = None,
                 clock: Callable[[], float] = time.perf_counter, sleep: Callable[[float], None] = time.sleep) -> None:
        if not rtf > 0:
            raise ValueError(f"the real-time factor must be > 0, got {rtf}")
        self.rtf, self.stop_if_late, self.status = rtf, stop_if_late, status
        self.clock, self.sleep = clock, sleep

    def on_start(self, view: RunView) -> None:
        self._view = view
        exp = view.experiment
        self._t0, self._behind = exp.start_time, BEHIND * exp.step / self.rtf
        self._late = np.zeros(exp.steps + 1)
        self._n = 0
        self._wall0: float | None = None
        self._last_t = exp.start_time
        self._next_status = 0.0
        self.warned = False
        self.misses = 0  # deadline misses so far

    def on_step(self, t: float, y: np.ndarray) -> None:
        now = self.clock()
        if self._wall0 is None:  # the first point starts the clock
            self._wall0 = self._next_status = now
            return
        due = self._wall0 + (t - self._t0) / self.rtf
        if now < due:
            if due - now > SPIN:
                self.sleep(due - now - SPIN)
            while self.clock() < due:
                pass
        else:
            late = now - due
            self._late[self._n] = late
            self.misses += 1
            if late > self._behind and not self.warned:
                self.warned = True
                message = (f"behind the wall clock by {1e3 * late:.1f} ms at t = {t:.6g} s: this machine cannot "
                           f"keep up at real-time factor {self.rtf:g}")
                if self.stop_if_late:
                    self._view.stop("live pacing", t, message)
                    return
                print(f"hsi-cosim live: {message}; going on", file=sys.stderr)
        self._n += 1
        self._last_t = t
        self._wall_last = self.clock()  # the point's work and wait done
        if self.status is not None and now >= self._next_status:  # about once a second
            self._next_status = now + 1.0
            late = self._late[:self._n]
            print(f"\rt = {t:8.2f} s  real-time factor {self.achieved:5.2f}  deadline misses {self.misses}"
                  f"  largest lateness {1e3 * late.max(initial=0.0):6.2f} ms", end="", file=self.status, flush=True)

    def on_finish(self, view: RunView, error: SimulationError | None) -> None:
        if self.status is not None and self._n:
            print(file=self.status)

    @property
    def achieved(self) -> float:
        """Simulated seconds per wall-clock second since the first point."""
        wall = self.clock() - self._wall0 if self._wall0 is not None else 0.0
        return (self._last_t - self._t0) / wall if wall > 0 else 0.0

    def summary(self) -> dict[str, float | int | bool]:
        """The pacing figures of summary.json."""
        late = self._late[:self._n]
        wall = self._wall_last - self._wall0 if self._n else 0.0  # the first point to the last
        return {"live": True, "target_real_time_factor": self.rtf,
                "achieved_real_time_factor": (self._last_t - self._t0) / wall if wall > 0 else None,
                "paced_wall_time_s": wall, "points": int(self._n), "deadline_misses": self.misses,
                "max_lateness_s": float(late.max(initial=0.0)),
                "p99_lateness_s": float(np.percentile(late, 99)) if late.size else 0.0,
                "fell_behind": self.warned}
