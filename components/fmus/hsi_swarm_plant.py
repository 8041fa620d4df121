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
    u + du s + d2u s^2/2 over the step (the first- and second-order holds). No output
    depends directly on an input. Initial output: q_r_0, dq_r_0. Theta_r = [m per
    coordinate, c per coordinate] is the true parameter vector of Y_r.
    """

    STRUCTURE = {"robots": 8, "dims": 2}
    model_description = "Swarm of fully actuated point robots (Liu, eqs. 3-4)"
    STATE = ("q", "dq", "zoh")
    INTERPOLATES_INPUTS = True

    @classmethod
    def interface(cls, structure: dict[str, int]) -> list[Var]:
        return [*plant_ports(structure),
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
        if KERNELS is not None:
            KERNELS.zoh_step(self.q, self.dq, self.u_r, self.u_e, *self.zoh.coefficients(h))
        else:
            self.q, self.dq = self.zoh.step(self.q, self.dq, self.u_r + self.u_e, h)
        control, external = self.input_rates("u_r"), self.input_rates("u_e")
        if control is not None:  # the inputs move over the step: their rates' exact response added
            if KERNELS is not None:
                KERNELS.zoh_rate_step(self.q, self.dq, control[0], external[0], control[1], external[1],
                                      *self.zoh.rate_terms.reshape(4, -1))
            else:
                self.zoh.rate_step(self.q, self.dq, control[0] + external[0], control[1] + external[1], h)
        if not all_finite(self.q, self.dq):
            raise FloatingPointError("non-finite swarm state")
