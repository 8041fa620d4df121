"""FMU source: the swarm-side adaptive controller of Fig. 2, eqs. (8), (11), (13), (20)-(24)."""
from __future__ import annotations

import numpy as np

from components.compiled import KERNELS
from components.controllers import SwarmLaw
from components.fmus import adaptive
from components.fmus.slave_base import HsiSlave as Fmi2Slave  # the pythonfmu loader finds "class X(Fmi2Slave):"
from components.fmus.slave_base import Var, positive, robot_labels
from components.fmus.swarm_common import (
    M_TASKS,
    check_forces,
    compiled_law,
    configure_tasks,
    distance_outputs,
    received_X_l,
    set_distances,
    structure_vars,
    task_outputs,
    task_parameters,
)
from components.tasks import RANK_TOL

_INPUTS = ("q_r", "dq_r", "X_l_delayed", "dX_l_delayed")


class SwarmController(Fmi2Slave):
    """u_r = Y_r Theta_hat_r - k_s s_r - k_p J_r^T p_r + k_d J_r^T de_r (11), Theta_hat_r' = -Gamma_r Y_r^T s_r (13).

    e_r = alpha X_l(t - T_l) - X_r with X_r = f_r(q_r) from the task list
    (centroids (20), variance (22)); s_r = dq_r - J_r^+ k_t e_r - (I - J_r^+ J_r) Psi_s (8)
    with J_r^+ = J_r^T (J_r J_r^T)^-1 and Psi_s = -grad f_a, f_a the weighted sum
    of the spread (23), obstacle (24) and inter-robot collision tasks. a_r is the
    exact derivative of v_r along the motion (see components.controllers.SwarmLaw).
    Direct feedthrough from all inputs; doStep integrates (13) exactly for held
    inputs, and by the trapezoidal rule where the host gives the inputs' derivatives
    (canInterpolateInputs): half a step of the rate at t_k, the other half from the
    law at the inputs given at t_(k+1), so Theta_hat_r then depends on those inputs
    too (components/fmus/adaptive.py). Initial output: the law on the inputs of Initialization Mode with
    Theta_hat_r_0. The obstacle weights w_o = R_o^2 - r_o^2 reproduce the
    paper's printed gradient (erratum 5). Built with structure jacobian = 1, it
    also gives K_r = du_r/d(q_r, dq_r), the interface Jacobian a SwarmPlant built
    alike steps with (docs/master.md): forward differences of (11), 2 rn more
    evaluations of the law at every communication point.
    """

    STRUCTURE = {"robots": 8, "dims": 2, "obstacles": 3, "jacobian": 0}  # jacobian 1: the output K_r
    model_description = "Swarm-side adaptive task-space controller with null-space tasks (Liu, eqs. 8, 11, 13, 20-24)"
    STATE = ("law", "dtheta", "_task_codes", *adaptive.STATE)
    NOT_STATE = ("_kernel_args",)
    INTERPOLATES_INPUTS = True

    @classmethod
    def interface(cls, structure: dict[str, int]) -> list[Var]:
        rn, lab = structure["robots"] * structure["dims"], robot_labels(structure["robots"], structure["dims"])
        return [
            *structure_vars(structure),
            received_X_l(),
            Var("dX_l_delayed", "input", "Master end-effector velocity received, dX_l(t - T_l)", "m/s", M_TASKS),
            Var("u_r", "output", "Control forces u_r, eq. (11)", "N", rn, depends=_INPUTS, labels=lab),
            *task_outputs(),
            Var("e_r", "output", "Tracking error e_r = alpha X_l(t - T_l) - X_r", size=M_TASKS,
                depends=("q_r", "X_l_delayed")),
            Var("s_r", "output", "Sliding variable s_r, eq. (8)", "m/s", rn, depends=_INPUTS, labels=lab),
            Var("p_r", "output", "p_r = J_r s_r = -k_t e_r + dX_r", size=M_TASKS, depends=_INPUTS),
            Var("Theta_hat_r", "output", "Adaptive estimate Theta_hat_r, eq. (13)", size=2 * rn, depends=_INPUTS,
                init_depends=(), init_params=("Theta_hat_r_0",)),
            *distance_outputs(structure),
            *([Var("K_r", "output", "Interface Jacobian du_r/d(q_r, dq_r) of (11), row-major (rn x 2 rn), by "
                   "forward differences", size=2 * rn * rn, depends=_INPUTS)] if structure.get("jacobian") else []),
            Var("alpha", "parameter", "Scale between master and swarm task spaces", start=10.0),
            Var("k_t", "parameter", "Task-space gain k_t", "1/s", start=1.0),
            Var("k_s", "parameter", "Gain k_sr on s_r", start=1.0),
            Var("k_p", "parameter", "Gain k_p on p_r", start=1.0),
            Var("k_d", "parameter", "Gain k_d on de_r", start=1.0),
            Var("Gamma_r", "parameter", "Diagonal of the adaptation gain Gamma_r", size=2 * rn, start=0.01),
            Var("Theta_hat_r_0", "parameter", "Initial estimate Theta_hat_r(0)", size=2 * rn, start=0.0),
            *task_parameters(structure),
        ]

    def configure(self) -> None:
        for name in ("alpha", "k_t", "k_s", "k_p", "k_d", "Gamma_r"):
            positive(name, getattr(self, name))
        tasks, autonomous = configure_tasks(self)
        r = self.structure["dims"]
        self.law = SwarmLaw(self.alpha, self.k_t, self.k_s, self.k_p, self.k_d, self.Gamma_r.copy(),
                            tasks, r, autonomous)
        self.Theta_hat_r[:] = self.Theta_hat_r_0
        self.dtheta = np.zeros_like(self.Theta_hat_r)
        adaptive.start(self, self.Theta_hat_r)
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
            self.s_r, self.p_r, self.dtheta, self.d_obstacle_min, self._theta_base)

    def compute_outputs(self) -> None:
        self._law()
        if self.structure.get("jacobian"):
            self._interface_jacobian()

    def _law(self) -> None:
        if compiled_law(self, KERNELS and KERNELS.swarm_law, self._half):
            return
        out = adaptive.evaluate_numpy(self, self.Theta_hat_r, lambda theta: self.law.evaluate(
            self.q_r, self.dq_r, self.X_l_delayed, self.dX_l_delayed, theta))
        self.u_r[:] = out.u
        check_forces(self)
        self.X_r[:] = out.X
        self.dX_r[:] = out.dX
        self.e_r[:] = out.e
        self.s_r[:] = out.s
        self.p_r[:] = out.p
        self.dtheta[:] = out.dtheta
        set_distances(self, out.d2_min, out.do2)

    def _interface_jacobian(self) -> None:
        """K_r = du_r/d(q_r, dq_r) by forward differences of (11) at the inputs now (X_l(t - T_l), dX_l(t - T_l) and
        Theta_hat_r held): 2 rn more evaluations of the law, each state moved by 1.5e-8 max(1, |x|)."""
        rn = self.q_r.size
        K = self.K_r.reshape(rn, 2 * rn)
        if KERNELS is not None and KERNELS.swarm_law_jacobian(*self._kernel_args[:13], self.u_r, K) >= 0.0:
            return
        x = np.concatenate([self.q_r, self.dq_r])
        for j in range(2 * rn):
            moved = x.copy()
            moved[j] += (step := 1.5e-8 * max(1.0, abs(x[j])))
            u = self.law.evaluate(moved[:rn], moved[rn:], self.X_l_delayed, self.dX_l_delayed, self.Theta_hat_r).u
            K[:, j] = (u - self.u_r) / step

    def advance(self, t: float, h: float) -> None:
        adaptive.advance(self, self.Theta_hat_r, h)
