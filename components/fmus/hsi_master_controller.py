"""FMU source: the master-side adaptive controller of Fig. 2, eqs. (7), (11), (13)."""
from __future__ import annotations

import numpy as np

from components import phantom_omni as omni
from components.compiled import KERNELS
from components.controllers import MasterLaw, SingularJacobianError
from components.fmus import adaptive
from components.fmus.slave_base import HsiSlave as Fmi2Slave  # the pythonfmu loader finds "class X(Fmi2Slave):"
from components.fmus.slave_base import Var, all_finite, positive

_INPUTS = ("q_l", "dq_l", "X_r_delayed", "dX_r_delayed")


class MasterController(Fmi2Slave):
    """u_l = Y_l Theta_hat_l - k_s s_l - k_p J_l^T p_l + k_d J_l^T de_l (11), Theta_hat_l' = -Gamma_l Y_l^T s_l (13).

    e_l = X_r(t - T_r)/alpha - X_l (erratum 1), s_l = dq_l - J_l^-1 k_t e_l (7),
    p_l = J_l s_l. u_l at t_k is computed from the inputs at t_k (direct
    feedthrough); doStep integrates (13) exactly for inputs held over the step
    (its right-hand side is then constant), and by the trapezoidal rule where the
    host gives the inputs' derivatives (canInterpolateInputs): half a step of the
    rate at t_k, the other half from the law at the inputs given at t_(k+1), so
    Theta_hat_l then depends on those inputs too (components/fmus/adaptive.py).
    Initial output: the law evaluated on
    the inputs of Initialization Mode with Theta_hat_l = Theta_hat_l_0. A
    singular J_l (tip on the q1 axis or q3 - q2 = +-pi/2) raises an error.
    """

    model_description = "Master-side adaptive task-space controller (Liu, eqs. 7, 11, 13)"
    STATE = ("law", "dtheta", *adaptive.STATE)
    NOT_STATE = ("_kernel_args",)
    INTERPOLATES_INPUTS = True

    @classmethod
    def interface(cls, structure: dict[str, int]) -> list[Var]:
        n_th = omni.N_THETA
        return [
            Var("q_l", "input", "Joint angles q_l", "rad", 3),
            Var("dq_l", "input", "Joint velocities dq_l", "rad/s", 3),
            Var("X_r_delayed", "input", "Swarm task values received, X_r(t - T_r)", size=3),
            Var("dX_r_delayed", "input", "Swarm task velocities received, dX_r(t - T_r)", size=3),
            Var("u_l", "output", "Joint control torques u_l, eq. (11)", "N.m", 3, depends=_INPUTS),
            Var("e_l", "output", "Tracking error e_l = X_r(t - T_r)/alpha - X_l", "m", 3,
                depends=("q_l", "X_r_delayed")),
            Var("s_l", "output", "Sliding variable s_l, eq. (7)", "rad/s", 3, depends=_INPUTS),
            Var("p_l", "output", "p_l = J_l s_l = -k_t e_l + dX_l", "m/s", 3, depends=_INPUTS),
            Var("Theta_hat_l", "output", "Adaptive estimate Theta_hat_l, eq. (13)", size=n_th, depends=_INPUTS,
                init_depends=()),
            Var("alpha", "parameter", "Scale between master and swarm task spaces", start=10.0),
            Var("k_t", "parameter", "Task-space gain k_t", "1/s", start=1.0),
            Var("k_s", "parameter", "Gain k_sl on s_l", start=1.0),
            Var("k_p", "parameter", "Gain k_p on p_l", start=1.0),
            Var("k_d", "parameter", "Gain k_d on de_l", start=1.0),
            Var("Gamma_l", "parameter", "Diagonal of the adaptation gain Gamma_l", size=n_th, start=0.01),
            Var("Theta_hat_l_0", "parameter", "Initial estimate Theta_hat_l(0)", size=n_th, start=0.0),
            Var("l1", "parameter", "Upper-arm length (kinematics known to the controller)", "m", start=25.0),
            Var("l2", "parameter", "Forearm length", "m", start=25.0),
        ]

    def configure(self) -> None:
        for name in ("alpha", "k_t", "k_s", "k_p", "k_d", "Gamma_l", "l1", "l2"):
            positive(name, getattr(self, name))
        self.law = MasterLaw(self.alpha, self.k_t, self.k_s, self.k_p, self.k_d,
                             self.Gamma_l.copy(), self.l1, self.l2)
        self.Theta_hat_l[:] = self.Theta_hat_l_0
        self.dtheta = np.zeros_like(self.Theta_hat_l)
        adaptive.start(self, self.Theta_hat_l)

    def bind_kernels(self) -> None:
        law = self.law
        self._kernel_args = (self.q_l, self.dq_l, self.X_r_delayed, self.dX_r_delayed, self.Theta_hat_l,
                             law.alpha, law.k_t, law.k_s, law.k_p, law.k_d, law.Gamma, law.l1, law.l2,
                             self.u_l, self.e_l, self.s_l, self.p_l, self.dtheta, self._theta_base)

    def compute_outputs(self) -> None:
        if KERNELS is not None:
            law = self.law
            det = KERNELS.master_law(*self._kernel_args, self._half)
            if abs(det) < law.singular_tol * law.l1 * law.l2 * (law.l1 + law.l2):  # as MasterLaw.evaluate
                where = np.array2string(self.q_l, precision=4)
                raise SingularJacobianError(f"master arm Jacobian J_l is singular at q_l = {where}")
            if not all_finite(self.u_l):
                raise FloatingPointError(f"non-finite u_l {self.u_l.tolist()} at t={self.time:.9g}")
            return
        out = adaptive.evaluate_numpy(self, self.Theta_hat_l, lambda theta: self.law.evaluate(
            self.q_l, self.dq_l, self.X_r_delayed, self.dX_r_delayed, theta))
        if not all_finite(out.u):
            raise FloatingPointError(f"non-finite u_l {out.u.tolist()} at t={self.time:.9g}")
        self.u_l[:] = out.u
        self.e_l[:] = out.e
        self.s_l[:] = out.s
        self.p_l[:] = out.p
        self.dtheta[:] = out.dtheta

    def advance(self, t: float, h: float) -> None:
        adaptive.advance(self, self.Theta_hat_l, h)
