"""Test FMU: y = k u (direct feedthrough), for master-algorithm tests with known answers."""
from components.fmus.slave_base import HsiSlave as Fmi2Slave
from components.fmus.slave_base import Var


class TestGain(Fmi2Slave):
    """Static gain y = k u."""

    model_description = "Static gain"

    @classmethod
    def interface(cls, structure: dict[str, int]) -> list[Var]:
        return [Var("u", "input", "Input"), Var("y", "output", "Output k u", depends=("u",)),
                Var("k", "parameter", "Gain", start=1.0)]

    def compute_outputs(self) -> None:
        self.y = self.k * self.u
