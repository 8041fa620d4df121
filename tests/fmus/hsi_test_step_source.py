"""Test FMU: a source that switches on at t_s, y = c + b (t - t_s) from then on, and gives dy/dt."""
from components.fmus.slave_base import HsiSlave as Fmi2Slave
from components.fmus.slave_base import Var


class TestStepSource(Fmi2Slave):
    """y = 0 before t_s, c + b (t - t_s) from t_s on; dy/dt = b from t_s on (maxOutputDerivativeOrder 1)."""

    model_description = "Switched ramp with its derivative"
    OUTPUT_DERIVATIVE_ORDER = 1

    @classmethod
    def interface(cls, structure: dict[str, int]) -> list[Var]:
        return [Var("y", "output", "Output", size=1), Var("t_s", "parameter", "Switch time", start=0.0),
                Var("c", "parameter", "Value at the switch", start=1.0),
                Var("b", "parameter", "Slope after the switch", start=0.5)]

    def on(self) -> bool:
        return self.time >= self.t_s - 1e-12

    def compute_outputs(self) -> None:
        self.y[0] = self.c + self.b * (self.time - self.t_s) if self.on() else 0.0

    def compute_output_rates(self) -> None:
        self.output_rate("y")[0] = self.b if self.on() else 0.0

    def advance(self, t: float, h: float) -> None:
        pass
