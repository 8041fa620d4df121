"""FMU source: the swarm-side adaptive controller of Fig. 2, eqs. (8), (11), (13), (20)-(24)."""
from __future__ import annotations

import numpy as np

from components.compiled import KERNELS
from components.controllers import SwarmLaw
from components.fmus.slave_base import HsiSlave as Fmi2Slave  # the pythonfmu loader finds "class X(Fmi2Slave):"
from components.fmus.slave_base import ParameterError, Var, all_finite, positive, require, robot_labels
from components.swarm import default_grid
from components.tasks import RANK_TOL, AutonomousTasks, distances, parse_tasks

M_TASKS = 3  # m: the master arm has 3 DOF
_INPUTS = ("q_r", "dq_r", "X_l_delayed", "dX_l_delayed")


class SwarmController(Fmi2Slave):
    """u_r = Y_r Theta_hat_r - k_s s_r - k_p J_r^T p_r + k_d J_r^T de_r (11), Theta_hat_r' = -Gamma_r Y_r^T s_r (13).

    e_r = alpha X_l(t - T_l) - X_r with X_r = f_r(q_r) from the task list
    (centroids (20), variance (22)); s_r = dq_r - J_r^+ k_t e_r - (I - J_r^+ J_r) Psi_s (8)
    with J_r^+ = J_r^T (J_r J_r^T)^-1 and Psi_s = -grad f_a, f_a the weighted sum
    of the spread (23), obstacle (24) and inter-robot collision tasks. a_r is the
    exact derivative of v_r along the motion (see components.controllers.SwarmLaw).
    Direct feedthrough from all inputs; doStep integrates (13) exactly for held
    inputs. Initial output: the law on the inputs of Initialization Mode with
    Theta_hat_r_0. The obstacle weights w_o = R_o^2 - r_o^2 reproduce the
    paper's printed gradient (erratum 5).
    """

    STRUCTURE = {"robots": 8, "dims": 2, "obstacles": 3}
    model_description = "Swarm-side adaptive task-space controller with null-space tasks (Liu, eqs. 8, 11, 13, 20-24)"
    STATE = ("law", "dtheta", "_task_codes")
    NOT_STATE = ("_kernel_args",)

    @classmethod
    def interface(cls, structure: dict[str, int]) -> list[Var]:
        n, r, n_o = structure["robots"], structure["dims"], structure["obstacles"]
        rn, lab = n * r, robot_labels(n, r)
        obs = tuple(f"obstacle {j + 1}" for j in range(n_o))
        centre_lab = tuple(f"obstacle {j + 1}, coordinate {k + 1}" for j in range(n_o) for k in range(r))
        paper_centres = [110.0, 40.0, 75.0, -2.0, 150.0, -5.0]
        centres = [(paper_centres[2 * j + k] if k < 2 and j < 3 else 0.0) for j in range(n_o) for k in range(r)]
        R_o = [22.0, 8.0, 8.0][:n_o] + [8.0] * max(0, n_o - 3)
        r_o = [16.0, 5.0, 5.0][:n_o] + [5.0] * max(0, n_o - 3)
        return [
            Var("robots", "local", "Number of robots n (structural)", type="Integer", start=n),
            Var("dims", "local", "Coordinates per robot r (structural)", type="Integer", start=r),
            Var("obstacles", "local", "Number of obstacles (structural)", type="Integer", start=n_o),
            Var("q_r", "input", "Robot positions q_r", "m", rn, labels=lab, start=default_grid(n, r)),
            Var("dq_r", "input", "Robot velocities dq_r", "m/s", rn, labels=lab),
            Var("X_l_delayed", "input", "Master end-effector received, X_l(t - T_l)", "m", M_TASKS),
            Var("dX_l_delayed", "input", "Master end-effector velocity received, dX_l(t - T_l)", "m/s", M_TASKS),
            Var("u_r", "output", "Control forces u_r, eq. (11)", "N", rn, depends=_INPUTS, labels=lab),
            Var("X_r", "output", "Task values X_r = f_r(q_r), eq. (5)", size=M_TASKS, depends=("q_r",)),
            Var("dX_r", "output", "Task velocities dX_r = J_r dq_r", size=M_TASKS, depends=("q_r", "dq_r")),
            Var("e_r", "output", "Tracking error e_r = alpha X_l(t - T_l) - X_r", size=M_TASKS,
                depends=("q_r", "X_l_delayed")),
            Var("s_r", "output", "Sliding variable s_r, eq. (8)", "m/s", rn, depends=_INPUTS, labels=lab),
            Var("p_r", "output", "p_r = J_r s_r = -k_t e_r + dX_r", size=M_TASKS, depends=_INPUTS),
            Var("Theta_hat_r", "output", "Adaptive estimate Theta_hat_r, eq. (13)", size=2 * rn,
                init_params=("Theta_hat_r_0",)),
            Var("d_obstacle_min", "output", "Smallest robot distance to each obstacle centre", "m", n_o,
                depends=("q_r",), labels=obs),
            Var("d_robot_min", "output", "Smallest distance between two robots", "m", depends=("q_r",)),
            Var("alpha", "parameter", "Scale between master and swarm task spaces", start=10.0),
            Var("k_t", "parameter", "Task-space gain k_t", "1/s", start=1.0),
            Var("k_s", "parameter", "Gain k_sr on s_r", start=1.0),
            Var("k_p", "parameter", "Gain k_p on p_r", start=1.0),
            Var("k_d", "parameter", "Gain k_d on de_r", start=1.0),
            Var("Gamma_r", "parameter", "Diagonal of the adaptation gain Gamma_r", size=2 * rn, start=0.01),
            Var("Theta_hat_r_0", "parameter", "Initial estimate Theta_hat_r(0)", size=2 * rn, start=0.0),
            Var("tasks", "parameter", "Teleoperation tasks, m = 3 of mean_1..mean_r (or mean_x/y/z) and variance",
                type="String", start="mean_x mean_y variance"),
            Var("w_spread", "parameter", "Weight of the inter-robot spread task (23)", start=1.0, min=0.0),
            Var("obstacle_centre", "parameter", "Obstacle centres", "m", n_o * r, start=centres, labels=centre_lab),
            Var("R_o", "parameter", "Avoidance distance R_o of each obstacle (24)", "m", n_o, start=R_o, labels=obs),
            Var("r_o", "parameter", "Smallest safe distance r_o of each obstacle (24)", "m", n_o, start=r_o,
                labels=obs),
            Var("w_o", "parameter", "Weight of each obstacle task (R_o^2 - r_o^2: the paper's gradient)",
                size=n_o, start=[R * R - s * s for R, s in zip(R_o, r_o)], min=0.0, labels=obs),
            Var("R_c", "parameter", "Inter-robot avoidance distance R", "m", start=5.0),
            Var("r_c", "parameter", "Inter-robot collision radius r", "m", start=3.0),
            Var("w_c", "parameter", "Weight of the inter-robot collision task", start=16.0, min=0.0),
        ]

    def configure(self) -> None:
        n, r = self.structure["robots"], self.structure["dims"]
        require(n >= 2, "robots", f"the swarm needs n >= 2 robots, got {n}")
        require(n * r > M_TASKS, "robots", f"rn = {n * r} must exceed m = {M_TASKS} (redundancy, Sec. II-B)")
        for name in ("alpha", "k_t", "k_s", "k_p", "k_d", "Gamma_r", "R_c", "r_c"):
            positive(name, getattr(self, name))
        require(self.r_c < self.R_c, "r_c", f"must be < R_c = {self.R_c:g}, got {self.r_c:g}")
        positive("r_o", self.r_o)
        for j, (R, s) in enumerate(zip(self.R_o, self.r_o)):
            require(s < R, f"r_o[{j + 1}]", f"must be < R_o[{j + 1}] = {R:g}, got {s:g}")
        try:
            tasks = parse_tasks(self.tasks, r)
        except ValueError as exc:
            raise ParameterError("tasks", str(exc)) from None
        require(len(tasks) == M_TASKS, "tasks", f"must give m = {M_TASKS} tasks to match the master, got {len(tasks)}")
        require(len(set(tasks)) == len(tasks), "tasks", "lists a task twice, so J_r loses row rank")
        autonomous = AutonomousTasks(r, self.w_spread, self.obstacle_centre.reshape(-1, r), self.R_o.copy(),
                                     self.r_o.copy(), self.w_o.copy(), self.R_c, self.r_c, self.w_c)
        self.law = SwarmLaw(self.alpha, self.k_t, self.k_s, self.k_p, self.k_d, self.Gamma_r.copy(),
                            tasks, r, autonomous)
        self.Theta_hat_r[:] = self.Theta_hat_r_0
        self.dtheta = np.zeros_like(self.Theta_hat_r)
        self._task_codes = np.array([j if kind == "mean" else -1 for kind, j in tasks], dtype=np.int64)

    def bind_kernels(self) -> None:
        if KERNELS is None:
            return
        law, auto = self.law, self.law.autonomous
        constants = KERNELS.pack_swarm_constants(alpha=law.alpha, k_t=law.k_t, k_s=law.k_s, k_p=law.k_p,
                                                 k_d=law.k_d, w_spread=auto.w_spread, R_c=auto.R_c, r_c=auto.r_c,
                                                 w_c=auto.w_c, rank_tol=RANK_TOL)
        self._kernel_args = (
            self.q_r, self.dq_r, self.X_l_delayed, self.dX_l_delayed, self.Theta_hat_r, law.Gamma, self._task_codes,
            law.r, constants, auto.centres, auto.R_o, auto.r_o, auto.w_o, self.u_r, self.X_r, self.dX_r, self.e_r,
            self.s_r, self.p_r, self.dtheta, self.d_obstacle_min)

    def compute_outputs(self) -> None:
        if KERNELS is not None:
            self.d_robot_min = KERNELS.swarm_law(*self._kernel_args)
            if self.d_robot_min >= 0.0:
                if not all_finite(self.u_r):
                    raise FloatingPointError(f"non-finite u_r at t={self.time:.9g}")
                return
        out = self.law.evaluate(self.q_r, self.dq_r, self.X_l_delayed, self.dX_l_delayed, self.Theta_hat_r)
        if not all_finite(out.u):
            raise FloatingPointError(f"non-finite u_r at t={self.time:.9g}")
        self.u_r[:] = out.u
        self.X_r[:] = out.X
        self.dX_r[:] = out.dX
        self.e_r[:] = out.e
        self.s_r[:] = out.s
        self.p_r[:] = out.p
        self.dtheta[:] = out.dtheta
        d_obstacle, self.d_robot_min = distances(out.d2_min, out.do2)
        self.d_obstacle_min[:] = d_obstacle

    def advance(self, t: float, h: float) -> None:
        if KERNELS is not None:
            KERNELS.add_scaled(self.Theta_hat_r, h, self.dtheta)  # (13), exact for inputs held over the step
        else:
            self.Theta_hat_r += h * self.dtheta
