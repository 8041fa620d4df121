"""Velocities from positions, for the devices and robots whose drivers send positions only (docs/ros2.md)."""
from __future__ import annotations

import math

import numpy as np


class VelocityFilter:
    """Joint velocities from positions (for drivers that send none): the backward difference over the
    stamps through a first-order low-pass of cutoff ``cutoff`` Hz, discretized exactly for each interval,
    so a constant rate v is met as v (1 - exp(-2 pi cutoff t))."""

    def __init__(self, cutoff: float, dq0: np.ndarray) -> None:
        self.omega = 2.0 * math.pi * cutoff
        self.dq = np.array(dq0, dtype=float)
        self.q: np.ndarray | None = None
        self.t_ns = 0

    def update(self, q: np.ndarray, t_ns: int) -> np.ndarray:
        if self.q is not None and t_ns > self.t_ns:
            dt = (t_ns - self.t_ns) / 1e9
            raw = (q - self.q) / dt
            self.dq += (1.0 - math.exp(-self.omega * dt)) * (raw - self.dq)
        self.q, self.t_ns = q.copy(), t_ns
        return self.dq
