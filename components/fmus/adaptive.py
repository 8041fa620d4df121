"""The adaptive update (13) over a communication step, shared by MasterController and SwarmController.

For inputs held over the step, the rate dtheta = -Gamma Y^T s is constant and one Euler step is exact. Where
the host gives the inputs' derivatives (canInterpolateInputs) it is the trapezoidal rule, second order: half a
step of the rate at t now, the other half when the law next runs, at the inputs given for t + h. dtheta does
not depend on Theta_hat, so that second half is explicit (the law computes dtheta, then Theta_hat, then u), and
it costs no evaluation beyond the one every communication point makes: the midpoint rule evaluated the law once
more, at the inputs' polynomial half a step on, for a somewhat smaller error at 17 % more time (docs/master.md).
Until that next evaluation the pending half is state: ``_theta_base`` (Theta_hat at t plus the first half) and
``_half`` (h/2; 0 when nothing is pending).
"""
from __future__ import annotations

from collections.abc import Callable
from typing import Any

import numpy as np

from components.compiled import KERNELS
from components.controllers import ControlOutput

STATE = ("_theta_base", "_half")


def start(slave: Any, theta: np.ndarray) -> None:
    """Nothing pending (Initialization Mode's estimate is Theta_hat_0)."""
    slave._theta_base = theta.copy()
    slave._half = 0.0


def evaluate_numpy(slave: Any, theta: np.ndarray, law: Callable[[np.ndarray], ControlOutput]) -> ControlOutput:
    """The numpy law now, ``law(theta)``; a pending half of (13) enters theta first, as the kernels do."""
    if slave._half:
        theta[:] = slave._theta_base + slave._half * law(slave._theta_base).dtheta
    return law(theta)


def advance(slave: Any, theta: np.ndarray, h: float) -> None:
    """(13) over [t, t + h] from slave.dtheta, the rate at t (the outputs are fresh when doStep advances)."""
    if slave._interpolating:  # the first half now, into the base; the law adds the second (evaluate_numpy)
        slave._half = 0.5 * h
        slave._theta_base[:] = theta
        theta, h = slave._theta_base, slave._half
    else:
        slave._half = 0.0
    if KERNELS is not None:
        KERNELS.add_scaled(theta, h, slave.dtheta)  # (13)
    else:
        theta += h * slave.dtheta
