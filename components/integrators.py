"""Fixed-step integrators used inside the FMUs and by the monolithic reference."""
from __future__ import annotations

import math
from collections.abc import Callable

import numpy as np


def rk4_step(f: Callable[[float, np.ndarray], np.ndarray], t: float, x: np.ndarray, h: float) -> np.ndarray:
    """One classical Runge-Kutta step of dx/dt = f(t, x)."""
    k1 = f(t, x)
    k2 = f(t + 0.5 * h, x + 0.5 * h * k1)
    k3 = f(t + 0.5 * h, x + 0.5 * h * k2)
    k4 = f(t + h, x + h * k3)
    return x + (h / 6.0) * (k1 + 2.0 * k2 + 2.0 * k3 + k4)


def rk4_integrate(f: Callable[[float, np.ndarray], np.ndarray], t: float, x: np.ndarray,
                  h: float, h_max: float) -> np.ndarray:
    """Integrate over [t, t + h] with equal RK4 sub-steps no longer than h_max."""
    n = max(1, math.ceil(h / h_max - 1e-9))
    dt = h / n
    for i in range(n):
        x = rk4_step(f, t + i * dt, x, dt)
    return x
