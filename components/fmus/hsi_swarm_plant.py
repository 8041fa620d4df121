"""FMU source: the swarm of Fig. 2, eqs. (3)-(4)."""
from __future__ import annotations

from components import swarm
from components.compiled import KERNELS
from components.fmus.slave_base import HsiSlave as Fmi2Slave  # the pythonfmu loader finds "class X(Fmi2Slave):"
from components.fmus.slave_base import Var, all_finite, positive
from components.fmus.swarm_common import plant_ports, robot_parameters


class SwarmPlant(Fmi2Slave):
    """n robots in R^r: m_i ddq_ri + c_i dq_ri = u_ri + u_ei (3)-(4), coordinates robot-major.

    doStep advances the linear dynamics exactly for u_r + u_e held over the step
    (matrix exponential of the zero-order-hold system), or, where the host gives
    the inputs' derivatives (canInterpolateInputs), exactly for the input polynomial
    u + du s + d2u s^2/2 over the step (the first- and second-order holds). Built
    with structure jacobian = 1, it takes K_r (the controller's du_r/d(q_r, dq_r)
    at the step's start, the interface Jacobian) and, where K_r is not zero, steps
    exactly for u_r + K_r (x - x_k), x = [q_r, dq_r]: the loop's own feedback
    within the step (docs/master.md, "Interface Jacobian"). No output depends
    directly on an input. Initial output: q_r_0, dq_r_0. Theta_r = [m per
    coordinate, c per coordinate] is the true parameter vector of Y_r.
    """

    STRUCTURE = {"robots": 8, "dims": 2, "jacobian": 0}  # jacobian 1: the input K_r
    model_description = "Swarm of fully actuated point robots (Liu, eqs. 3-4)"
    STATE = ("q", "dq", "zoh")
    INTERPOLATES_INPUTS = True

    @classmethod
    def interface(cls, structure: dict[str, int]) -> list[Var]:
        rn = structure["robots"] * structure["dims"]
        return [*plant_ports(structure),
                *([Var("K_r", "input", "Interface Jacobian du_r/d(q_r, dq_r) at the step's start, row-major (rn x "
                       "2 rn; all 0: u_r held)", size=2 * rn * rn)] if structure.get("jacobian") else []),
                Var("Theta_r", "calculatedParameter", "True dynamic parameters Theta_r = [m..., c...] of Y_r",
                    size=2 * structure["robots"] * structure["dims"], init_params=("m", "c")),
                *robot_parameters(structure)]

    def configure(self) -> None:
        positive("m", self.m)
        r = self.structure["dims"]
        self.Theta_r[:] = swarm.theta_r(self.m, self.c, r)
        self.zoh = swarm.ZohSwarm(self.m, self.c, r)
        self.q, self.dq = self.q_r_0.copy(), self.dq_r_0.copy()

    def compute_outputs(self) -> None:
        self.q_r[:] = self.q
        self.dq_r[:] = self.dq

    def advance(self, t: float, h: float) -> None:
        if self.structure.get("jacobian") and self.K_r.any():
            self._feedback_step(h)
        else:
            self._polynomial_step(h)
        if not all_finite(self.q, self.dq):
            raise FloatingPointError("non-finite swarm state")

    def _polynomial_step(self, h: float) -> None:
        """The exact step for the inputs' polynomials: rates zero (the views' values where the host gave none)
        make it the zero-order hold's."""
        (du_r, d2u_r), (du_e, d2u_e) = self.input_rate_views("u_r"), self.input_rate_views("u_e")
        if KERNELS is not None:
            KERNELS.zoh_step(self.q, self.dq, self.u_r, self.u_e, du_r, du_e, d2u_r, d2u_e, self.zoh.terms(h))
        else:
            self.q, self.dq = self.zoh.step(self.q, self.dq, self.u_r + self.u_e, h, du_r + du_e, d2u_r + d2u_e)

    def _feedback_step(self, h: float) -> None:
        control, external = self.input_rates("u_r"), self.input_rates("u_e")
        rates = (None, None) if control is None else (control[0] + external[0], control[1] + external[1])
        r = self.structure["dims"]
        self.q, self.dq = swarm.feedback_step(self.q, self.dq, self.u_r + self.u_e, self.K_r.reshape(self.q.size, -1),
                                              swarm.coordinate_values(self.m, r), swarm.coordinate_values(self.c, r),
                                              h, *rates)
