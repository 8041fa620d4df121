"""The paper's system with another number of robots: the choices of ``scenarios/swarm128.json`` carried to n.

``scaled_swarm(raw, n)`` takes a scenario of that family (swarm128.json's
document) and returns one for n robots. What scales, and why:

- alpha by n / n_0, so that the variance targets (alpha x 4 and alpha x 15 m^2)
  leave n robots room to keep their collision distance (the area a robot needs
  is fixed, so the variance the swarm needs grows with n);
- the obstacles' centres by the same factor (every task-space position is alpha
  times the master's), their radii R_o, r_o by its square root (the swarm's
  extent is the square root of its variance), and w_o = R_o^2 - r_o^2 as in
  swarm128.json;
- the start: a grid of robots 6 m apart, twice as wide as deep (16 x 8 for 128),
  centred on alpha X_l(0), the master's image.

Everything else (the human's schedule, gains, R_c, r_c, the channels) is kept.
"""
from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np

from components import phantom_omni as omni

SPACING = 6.0  # m between neighbours of the start grid


def start_grid(n: int, centre: np.ndarray, spacing: float = SPACING) -> np.ndarray:
    """n planar positions on a grid twice as wide as deep, row by row, centred on ``centre`` (flat, 2n)."""
    depth = max(1, round(math.sqrt(n / 2.0)))
    width = math.ceil(n / depth)
    points = np.array([(i % width, i // width) for i in range(n)], dtype=float) * spacing
    points -= (points.max(axis=0) + points.min(axis=0)) / 2.0
    return (points + centre).ravel()


def scaled_swarm(raw: dict[str, Any], robots: int, step: float | None = None) -> dict[str, Any]:
    """A copy of ``raw`` (a planar human-swarm scenario whose roles are named in its analysis block) for
    ``robots`` robots, scaled as the module docstring says; ``step``: another communication step [s]."""
    out = copy.deepcopy(raw)
    roles = out["analysis"]
    ctrl = out["instances"][roles["swarm_controller"]]
    plant = out["instances"][roles["swarm"]]
    master = out["instances"][roles["master_controller"]]
    arm = out["instances"][roles["master_arm"]]["parameters"]
    n0 = ctrl["structure"]["robots"]
    scale = robots / n0
    p = ctrl["parameters"]
    alpha = p["alpha"] * scale
    p["alpha"] = master["parameters"]["alpha"] = alpha
    p["obstacle_centre"] = [c * scale for c in p["obstacle_centre"]]
    p["R_o"] = [R * math.sqrt(scale) for R in p["R_o"]]
    p["r_o"] = [r * math.sqrt(scale) for r in p["r_o"]]
    p["w_o"] = [R * R - r * r for R, r in zip(p["R_o"], p["r_o"])]
    ctrl["structure"]["robots"] = plant["structure"]["robots"] = robots
    X_l_0 = omni.f_l(np.array(arm["q_l_0"], dtype=float), float(arm["l1"]), float(arm["l2"]))
    plant["parameters"]["q_r_0"] = [round(float(v), 9) for v in start_grid(robots, alpha * X_l_0[:2])]
    out["name"] = f"swarm{robots}"
    if step is not None:
        out["experiment"]["step"] = step
    out["description"] = (f"The paper's system and human schedule with {robots} planar robots, "
                          f"scaled from {raw['name']}.json by hsi_cosim.paper.scaled (alpha = {alpha:g}).")
    return out
