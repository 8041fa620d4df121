"""FMU source: the human operator of Fig. 2 (Sec. V)."""
from __future__ import annotations

from components.fmus.slave_base import HsiSlave as Fmi2Slave  # the pythonfmu loader finds "class X(Fmi2Slave):"
from components.fmus.slave_base import ParameterError, Var
from components.human import HumanOperator as HumanModel
from components.human import parse_schedule, read_force_table

PAPER_SCHEDULE = "20: 8, 2, 4; 50: 8, 2, 15; 80: 14, 2, 15; 100: 14, 2, 4"


class HumanOperator(Fmi2Slave):
    """Spring-damper human: F_l = K (X_d(t) - X_l) - B dX_l; F_l = 0 before the first segment.

    Non-passive when asked (the paper's future work, Sec. VI): + B_neg dX_l (negative
    damping) + F_ext sin(2 pi f_ext t) (a force independent of the motion; constant
    for f_ext = 0), from the first segment on. Both default to 0, the paper's
    passive operator.

    With target_source = "input" the target X_d is the input X_target at all times
    (no free motion): how `hsi-cosim live --mouse` lets the operator drag it.

    With force_table (a CSV of time and three force columns, relative to the scenario;
    a live run's operator.csv) F_l is the recorded force, linear in between and held
    outside the table, whatever the arm does: an operator who does not answer.

    Feedthrough: F_l depends directly on X_l, dX_l and X_target. Initial output: the force
    at the start time for the inputs given in Initialization Mode.

    Derivatives (FMI 2.0): it takes the inputs' derivatives (canInterpolateInputs) and gives
    dF_l/dt (maxOutputDerivativeOrder 1) for them: K (dX_d/dt - dX_l/dt) + (B_neg - B)
    d(dX_l)/dt + the cosine of F_ext, exact between the schedule's switches (inputs without
    derivatives: held), so that a master extrapolates F_l from its slope after a switch
    instead of across the jump (docs/master.md, "Coupling").
    """

    model_description = "Human operator: spring-damper towards a scheduled end-effector target"
    STATE = ("model",)
    NOT_STATE = ("_input_rates", "_rate_of_F_l")
    INTERPOLATES_INPUTS = True  # its input derivatives give the output's
    OUTPUT_DERIVATIVE_ORDER = 1

    @classmethod
    def interface(cls, structure: dict[str, int]) -> list[Var]:
        return [
            Var("X_l", "input", "Master end-effector position X_l", "m", 3),
            Var("dX_l", "input", "Master end-effector velocity dX_l", "m/s", 3),
            Var("X_target", "input", "Target X_d when target_source is 'input' (e.g. the live view's mouse)", "m", 3),
            Var("F_l", "output", "Force of the human on the end-effector F_l", "N", 3,
                depends=("X_l", "dX_l", "X_target")),
            Var("K", "parameter", "Stiffness of the human's arm", "N/m", start=1.0, min=0.0),
            Var("B", "parameter", "Damping of the human's arm", "N.s/m", start=1.0, min=0.0),
            Var("B_neg", "parameter", "Negative damping: energy injected as B_neg dX_l", "N.s/m", start=0.0,
                min=0.0),
            Var("F_ext", "parameter", "Amplitude of a force independent of the motion, F_ext sin(2 pi f_ext t)",
                "N", 3, start=0.0),
            Var("f_ext", "parameter", "Frequency of F_ext (0: a constant force)", "1/s", start=0.0, min=0.0),
            Var("target_source", "parameter", "Where X_d comes from: 'schedule' or 'input' (X_target, at all times)",
                type="String", start="schedule"),
            Var("schedule", "parameter", "Target schedule 'start_time: x, y, z; ...' (times in s, "
                "targets in m, increasing times; free motion before the first)", type="String",
                start=PAPER_SCHEDULE),
            Var("force_table", "parameter", "A recorded force F_l(t): CSV of time and three forces ('': the "
                "spring-damper)", type="String", start="", file=True),
        ]

    def configure(self) -> None:
        try:
            segments = parse_schedule(self.schedule)
        except ValueError as exc:
            raise ParameterError("schedule", str(exc)) from None
        if self.target_source not in ("schedule", "input"):
            raise ParameterError("target_source", f"must be 'schedule' or 'input', got {self.target_source!r}")
        try:
            table = read_force_table(self.force_table) if self.force_table else None
        except ValueError as exc:
            raise ParameterError("force_table", str(exc)) from None
        self.model = HumanModel(self.K, self.B, segments, self.B_neg, tuple(self.F_ext.tolist()), self.f_ext,
                                table)

    def bind_kernels(self) -> None:
        self._input_rates = self.first_rates("X_l", "dX_l", "X_target")  # zeros (held), given
        self._rate_of_F_l = self.output_rate("F_l")

    def compute_outputs(self) -> None:
        target = self.X_target if self.target_source == "input" else None
        self.model.force_into(self.F_l, self.time, self.X_l, self.dX_l, target)

    def compute_output_rates(self) -> None:
        self.model.rate_into(self._rate_of_F_l, self.time, self._input_rates[self._flags[2]],
                             self.target_source == "input")

    def advance(self, t: float, h: float) -> None:
        pass  # memoryless
