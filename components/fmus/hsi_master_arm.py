"""FMU source: the master arm of Fig. 2, a 3-DOF Phantom Omni, eqs. (1)-(2)."""
from __future__ import annotations

import math

import numpy as np

from components import phantom_omni as omni
from components.compiled import KERNELS
from components.fmus.slave_base import HsiSlave as Fmi2Slave  # the pythonfmu loader finds "class X(Fmi2Slave):"
from components.fmus.slave_base import Var, all_finite, positive, require
from components.integrators import rk4_integrate

_PHYSICAL = [
    ("m1", "Mass of the turret (drops out of the dynamics)", "kg", 0.5),
    ("m2", "Mass of the upper arm", "kg", 0.3),
    ("m3", "Mass of the forearm", "kg", 0.6),
    ("l1", "Length of the upper arm", "m", 25.0),
    ("l2", "Length of the forearm", "m", 25.0),
    ("I1x", "Turret inertia about x (drops out)", "kg.m2", 0.2),
    ("I1y", "Turret inertia about y", "kg.m2", 0.2),
    ("I1z", "Turret inertia about z (drops out)", "kg.m2", 0.1),
    ("I2x", "Upper-arm inertia about x", "kg.m2", 0.4),
    ("I2y", "Upper-arm inertia about y", "kg.m2", 0.1),
    ("I2z", "Upper-arm inertia about z", "kg.m2", 0.3),
    ("I3x", "Forearm inertia about x", "kg.m2", 0.1),
    ("I3y", "Forearm inertia about y", "kg.m2", 0.2),
    ("I3z", "Forearm inertia about z", "kg.m2", 0.3),
    ("g", "Gravitational acceleration (along -y)", "m/s2", 0.0),
]


class MasterArm(Fmi2Slave):
    """Phantom Omni dynamics M_l ddq_l + C_l dq_l + g_l = u_l + J_l^T F_l (1), X_l = f_l(q_l) (2).

    doStep integrates the dynamics with u_l and F_l held, by RK4 sub-steps no
    longer than h_max; where the host gives the inputs' derivatives
    (canInterpolateInputs), with u_l and F_l their polynomials over the step, each
    stage at its own time. No output depends directly on an input. Initial output:
    q_l_0, dq_l_0 and their images under f_l and J_l. Theta_l is the true
    parameter vector of the regressor (docs/model.md, section 1), for analyses.
    """

    model_description = "3-DOF Phantom Omni master arm (Liu, eqs. 1-2)"
    STATE = ("x",)
    INTERPOLATES_INPUTS = True

    @classmethod
    def interface(cls, structure: dict[str, int]) -> list[Var]:
        return [
            Var("u_l", "input", "Joint control torques u_l", "N.m", 3),
            Var("F_l", "input", "Force of the human on the end-effector F_l", "N", 3),
            Var("q_l", "output", "Joint angles q_l", "rad", 3),
            Var("dq_l", "output", "Joint velocities dq_l", "rad/s", 3),
            Var("X_l", "output", "End-effector position X_l = f_l(q_l)", "m", 3),
            Var("dX_l", "output", "End-effector velocity dX_l = J_l dq_l", "m/s", 3),
            Var("Theta_l", "calculatedParameter", "True dynamic parameters Theta_l of the regressor Y_l",
                size=omni.N_THETA),
            *[Var(name, "parameter", text, unit, start=value, min=0.0) for name, text, unit, value in _PHYSICAL],
            Var("q_l_0", "parameter", "Initial joint angles q_l(0)", "rad", 3, start=[-0.2, 0.1, 0.2]),
            Var("dq_l_0", "parameter", "Initial joint velocities dq_l(0)", "rad/s", 3, start=0.0),
            Var("h_max", "parameter", "Longest internal RK4 sub-step", "s", start=1e-3, min=0.0),
        ]

    def configure(self) -> None:
        positive("l1", self.l1)
        positive("l2", self.l2)
        positive("h_max", self.h_max)
        params = omni.OmniParameters(**{name: float(getattr(self, name)) for name, *_ in _PHYSICAL})
        self.Theta_l[:] = omni.theta_l(params)
        # M_l must be positive definite for the dynamics (1) to be defined.
        require(bool(np.all(np.linalg.eigvalsh(omni.M_l(self.q_l_0, self.Theta_l)) > 0.0)), "m2",
                "the masses and inertias give an inertia matrix M_l that is not positive definite")
        self.x: np.ndarray | None = None

    def start(self) -> None:
        self.x = np.concatenate([self.q_l_0, self.dq_l_0])

    def compute_outputs(self) -> None:
        x = self.x
        if x is None:  # Initialization Mode: the state is the start value
            x = np.concatenate([self.q_l_0, self.dq_l_0])
        if KERNELS is not None:
            KERNELS.arm_outputs(x, self.l1, self.l2, self.q_l, self.dq_l, self.X_l, self.dX_l)
            return
        q, dq = x[:3], x[3:]
        self.q_l[:] = q
        self.dq_l[:] = dq
        self.X_l[:] = omni.f_l(q, self.l1, self.l2)
        self.dX_l[:] = omni.J_l(q, self.l1, self.l2) @ dq

    def advance(self, t: float, h: float) -> None:
        th, l1, l2, u, F = self.Theta_l, self.l1, self.l2, self.u_l, self.F_l  # held, or their polynomials
        n = max(1, math.ceil(h / self.h_max - 1e-9))
        if KERNELS is not None:
            x = self.x.copy()  # the state stays as it was if the step fails
            # the rates' views are zero where none were given: the held inputs
            KERNELS.arm_rk4(x, u, *self.input_rate_views("u_l"), F, *self.input_rate_views("F_l"), th, l1, l2, h, n)
        else:
            rates_u, rates_F = self.input_rates("u_l"), self.input_rates("F_l")

            def rhs(t_s: float, x: np.ndarray) -> np.ndarray:  # (1) with tau = u_l + J_l^T F_l
                if rates_u is None:
                    return omni.state_derivative(x, u, F, th, l1, l2)
                s = t_s - t
                return omni.state_derivative(x, u + rates_u[0] * s + 0.5 * rates_u[1] * s * s,
                                             F + rates_F[0] * s + 0.5 * rates_F[1] * s * s, th, l1, l2)

            x = rk4_integrate(rhs, t, self.x, h, self.h_max)
        if not all_finite(x):
            raise FloatingPointError(f"non-finite arm state {x.tolist()}")
        self.x = x
