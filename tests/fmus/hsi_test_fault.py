"""Test FMU: an integrator whose doStep takes its process down once t >= fault_at, for the out-of-process tests
(only ever run in a worker: in process it would take its host down, or hang it)."""
import os
import signal
import time

from components.fmus.slave_base import HsiSlave as Fmi2Slave
from components.fmus.slave_base import Var

FAULTS = {1: "crash (SIGSEGV)", 2: "hang", 3: "exit (status 3)"}


class TestFault(Fmi2Slave):
    """dx/dt = u, y = x; from t >= fault_at, doStep does what `fault` names (FAULTS)."""

    model_description = "Integrator that crashes, hangs or exits"
    STATE = ("x",)

    @classmethod
    def interface(cls, structure: dict[str, int]) -> list[Var]:
        return [Var("u", "input", "Rate"), Var("y", "output", "State x"),
                Var("fault", "parameter", "1 crash, 2 hang, 3 exit", start=1.0),
                Var("fault_at", "parameter", "Time from which doStep fails so", "s", start=1e300)]

    def configure(self) -> None:
        self.x = 0.0

    def compute_outputs(self) -> None:
        self.y = self.x

    def advance(self, t: float, h: float) -> None:
        if t >= self.fault_at:
            if self.fault == 1:
                os.kill(os.getpid(), signal.SIGSEGV)
            elif self.fault == 2:
                time.sleep(3600)
            else:
                os._exit(3)
        self.x += h * self.u
