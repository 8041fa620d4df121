"""The paper's system with another number of robots: the choices of ``scenarios/swarm128.json`` carried to n.

``scaled_swarm(raw, n)`` takes a scenario of that family (swarm128.json's
document) and returns one for n robots. What scales, and why:

- alpha by max(n, 16) / n_0, so that the variance targets (alpha x 4 and
  alpha x 15 m^2) leave n robots room to keep their collision distance (the area
  a robot needs is fixed, so the variance the swarm needs grows with n); below 16
  robots alpha stays at the paper's 10 (for n_0 = 128, alpha_0 = 80);
- the obstacles' centres by the same factor (every task-space position is alpha
  times the master's), their radii R_o, r_o by its square root (the swarm's
  extent is the square root of its variance), and w_o = R_o^2 - r_o^2 as in
  swarm128.json;
- the start: a grid of robots 6 m apart, twice as wide as deep (16 x 8 for 128),
  centred on alpha X_l(0), the master's image;
- above n_0 robots, the human's centroid moves (the schedule's x and y, measured
  from X_l(0)) divided by n / n_0: the swarm then travels the metres it travels
  in swarm128.json, at its speeds, where alpha times the human's moves would be
  n / n_0 times faster (1024 robots: 20 m a step of 5 ms; their spacing is 5 m).

Everything else (the human's schedule, gains, R_c, r_c, the channels) is kept.
Checks of the paper that do not apply are declared so: its absolute tracking
bounds where alpha is not its 10, and a robot entering the largest obstacle's
band (the obstacles move with the path while the swarm's width grows only as
the square root of n).
"""
from __future__ import annotations

import copy
import math
from typing import Any

import numpy as np

from components import phantom_omni as omni
from components.human import format_schedule, parse_schedule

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
    scale = max(robots, n0 / 8) / n0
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
    if scale > 1.0:
        human = out["instances"][roles["human"]]["parameters"]
        segments = [(t, [*(X_l_0[:2] + (x[:2] - X_l_0[:2]) / scale), x[2]])
                    for t, x in parse_schedule(human["schedule"])]
        human["schedule"] = format_schedule([(t, [round(float(v), 6) for v in x]) for t, x in segments])
    out["name"] = f"swarm{robots}"
    if step is not None:
        out["experiment"]["step"] = step
    out["description"] = (f"The paper's system and human schedule with {robots} planar robots, "
                          f"scaled from {raw['name']}.json by hsi_cosim.paper.scaled (alpha = {alpha:g}).")
    out["choices"] = {"alpha, obstacles, q_r_0": f"{raw['name']}.json's choices carried to {robots} robots by "
                      "hsi_cosim.paper.scaled: alpha and the obstacle centres times n / n_0, the obstacle radii "
                      "times its square root, a start grid 6 m apart on alpha X_l(0)."}
    out["checks_not_applicable"] = {
        "a_robot_entered_largest_R_o": "the obstacles, scaled with the path, lie off the swarm's way, whose "
                                       "width grows as the square root of n"}
    if alpha != 10.0:  # the paper's tracking bounds are absolute, made for its alpha = 10
        why = f"the paper's bound is absolute, for alpha = 10; here alpha = {alpha:g}"
        out["checks_not_applicable"].update({"tracking_below_0.2_at_segment_ends": why,
                                             "tracking_below_0.05_at_stop": why})
    return out
