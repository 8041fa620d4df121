"""What the haptic-device bridges declare alike: the arm's state outputs and the device's limits, and their
checks (DeviceBridge over UDP, RosDevice over ROS 2; docs/model.md, "The device link")."""
from __future__ import annotations

from typing import Any

import numpy as np

from components.fmus.declarations import Var, positive, require

# The Phantom Omni's limits (docs/model.md, "The device link"): peak force 3.3 N through the Jacobian with
# links of 0.134 m; joint ranges as an envelope about the model's home pose; a hand's speed.
U_MAX = [0.88, 0.44, 0.44]
Q_MIN, Q_MAX = [-0.98, -1.75, -2.06], [0.98, 1.75, 2.06]
DQ_MAX = 20.0


def arm_outputs() -> list[Var]:
    """The device's state as the master arm's: q_l, dq_l and their images X_l, dX_l."""
    return [
        Var("q_l", "output", "Joint angles q_l of the newest device state", "rad", 3),
        Var("dq_l", "output", "Joint velocities dq_l of the newest device state", "rad/s", 3),
        Var("X_l", "output", "End-effector position X_l = f_l(q_l)", "m", 3),
        Var("dX_l", "output", "End-effector velocity dX_l = J_l dq_l", "m/s", 3),
    ]


def arm_parameters() -> list[Var]:
    """The torque limit, the range a state may report, the links and the state before the first one."""
    return [
        Var("u_max", "parameter", "Torque limit per joint", "N.m", 3, start=U_MAX, min=0.0),
        Var("q_min", "parameter", "Lowest joint angles a state may report", "rad", 3, start=Q_MIN),
        Var("q_max", "parameter", "Highest joint angles a state may report", "rad", 3, start=Q_MAX),
        Var("dq_max", "parameter", "Highest joint speed a state may report", "rad/s", start=DQ_MAX, min=0.0),
        Var("l1", "parameter", "Upper-arm length (for X_l)", "m", start=25.0),
        Var("l2", "parameter", "Forearm length (for X_l)", "m", start=25.0),
        Var("q_l_0", "parameter", "Joint angles before the first state arrives", "rad", 3, start=[-0.2, 0.1, 0.2]),
        Var("dq_l_0", "parameter", "Joint velocities before the first state arrives", "rad/s", 3, start=0.0),
    ]


def check_arm(m: Any) -> None:
    """The arm's parameters of a bridge ``m`` (ParameterError naming the first one wrong)."""
    positive("l1", m.l1)
    positive("l2", m.l2)
    require(bool(np.all(m.q_min < m.q_max)), "q_min", "must be below q_max in every joint")
    require(bool(np.all((m.q_l_0 >= m.q_min) & (m.q_l_0 <= m.q_max))), "q_l_0",
            f"must lie within [q_min, q_max] = [{m.q_min.tolist()}, {m.q_max.tolist()}], got {m.q_l_0.tolist()}")
    require(bool(np.all(np.abs(m.dq_l_0) <= m.dq_max)), "dq_l_0", f"must be within dq_max = {m.dq_max:g}")


def valid_state(m: Any, q: np.ndarray, dq: np.ndarray) -> bool:
    """Whether a reported state is finite and within [q_min, q_max] and dq_max (NaN fails)."""
    return bool(np.all(q >= m.q_min) and np.all(q <= m.q_max) and np.all(np.abs(dq) <= m.dq_max))
