"""Test FMU: dx/dt = u, y = x (no direct feedthrough), exact for u held over a step."""
import warnings

from components.fmus.slave_base import HsiSlave as Fmi2Slave
from components.fmus.slave_base import Var


class TestIntegrator(Fmi2Slave):
    """Integrator with start value x0; fails in doStep once t >= fail_at (for failure tests)."""

    model_description = "Integrator"
    STATE = ("x",)

    @classmethod
    def interface(cls, structure: dict[str, int]) -> list[Var]:
        return [Var("u", "input", "Rate"), Var("y", "output", "State x"),
                Var("x0", "parameter", "Initial state", start=1.0),
                Var("fail_at", "parameter", "Time from which doStep raises", "s", start=1e300)]

    def configure(self) -> None:
        self.x = self.x0

    def compute_outputs(self) -> None:
        self.y = self.x

    def advance(self, t: float, h: float) -> None:
        if t >= self.fail_at:
            warnings.warn("the state is about to fail", RuntimeWarning, stacklevel=1)
            raise RuntimeError(f"deliberate failure at t = {t:g}")
        self.x += h * self.u
