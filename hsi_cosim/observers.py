"""Observers of a co-simulation run: recording and progress reporting."""
from __future__ import annotations

import sys
import time

import numpy as np

from hsi_cosim.errors import SimulationError
from hsi_cosim.master import CoSimulation


class Recorder:
    """Records the chosen signals at every output interval (and at the last step reached)."""

    def __init__(self, signals: list[tuple[str, str]], output_interval: float) -> None:
        self.columns = [f"{inst}.{var}" for inst, var in signals]
        self.interval = output_interval
        self.times: list[float] = []
        self.rows: list[np.ndarray] = []

    def on_start(self, sim: CoSimulation) -> None:
        self._idx = np.array([sim.index[c] for c in self.columns], dtype=np.intp)
        self._t0 = sim.experiment.start_time
        self._every = max(1, int(round(self.interval / sim.experiment.step)))
        self._h = sim.experiment.step
        self._last: tuple[float, np.ndarray] | None = None

    def on_step(self, t: float, y: np.ndarray) -> None:
        k = int(round((t - self._t0) / self._h))
        if k % self._every == 0:
            self.times.append(t)
            self.rows.append(y[self._idx].copy())
            self._last = None
        else:
            self._last = (t, y[self._idx].copy())

    def on_finish(self, sim: CoSimulation, error: SimulationError | None) -> None:
        if self._last is not None:  # keep the last point reached, e.g. just before a failure
            self.times.append(self._last[0])
            self.rows.append(self._last[1])

    def data(self) -> tuple[np.ndarray, np.ndarray]:
        """(times, values) with values[k, j] the j-th column at times[k]."""
        if not self.rows:
            return np.zeros(0), np.zeros((0, len(self.columns)))
        return np.array(self.times), np.vstack(self.rows)


class Progress:
    """A tqdm progress bar in simulated seconds, shown once a run takes longer than ``delay`` s."""

    def __init__(self, delay: float = 1.0) -> None:
        self.delay = delay

    def on_start(self, sim: CoSimulation) -> None:
        from tqdm import tqdm

        exp = sim.experiment
        self._bar = tqdm(total=exp.stop_time - exp.start_time, unit="s sim", delay=self.delay, file=sys.stderr,
                         bar_format="{l_bar}{bar}| {n:.1f}/{total:.1f} s [{elapsed}<{remaining}]", leave=False)
        self._t0, self._shown, self._next = exp.start_time, 0.0, time.perf_counter() + 0.1

    def on_step(self, t: float, y: np.ndarray) -> None:
        now = time.perf_counter()
        if now >= self._next:  # throttle: the bar costs nothing on most steps
            self._bar.update(t - self._t0 - self._shown)
            self._shown = t - self._t0
            self._next = now + 0.1

    def on_finish(self, sim: CoSimulation, error: SimulationError | None) -> None:
        self._bar.close()
