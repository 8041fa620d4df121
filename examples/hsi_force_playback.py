"""Example FMU of one's own: plays back a recorded force F_l(t) instead of the human operator.

Build it with ``python -m fmu_build --script examples/hsi_force_playback.py --out build/fmus``
and use it in a scenario in place of the HumanOperator (see
examples/recorded_human.json). The table is a results.csv of an earlier run (or
any CSV with a "time" column and the three force columns); values between rows
are interpolated linearly, and held before the first and after the last row.
"""
from __future__ import annotations

import numpy as np

from components.fmus.slave_base import HsiSlave as Fmi2Slave  # the pythonfmu loader finds "class X(Fmi2Slave):"
from components.fmus.slave_base import ParameterError, Var


class ForcePlayback(Fmi2Slave):
    """F_l(t) from a table; no inputs, so no feedthrough. Initial output: the table at the start time."""

    model_description = "Recorded end-effector force F_l(t), played back from a CSV table"
    NOT_STATE = ("t_table", "F_table")  # read from the table at configure: derived, not state

    @classmethod
    def interface(cls, structure: dict[str, int]) -> list[Var]:
        return [
            Var("F_l", "output", "Recorded force on the end-effector F_l(t)", "N", 3),
            Var("table", "parameter", "CSV file with a time column and the force columns", type="String",
                start="results.csv"),
            Var("columns", "parameter", "Names of the three force columns, comma-separated", type="String",
                start="human.F_l[1],human.F_l[2],human.F_l[3]"),
        ]

    def configure(self) -> None:
        try:
            with open(self.table) as f:
                header = [c.strip().strip('"') for c in f.readline().split(",")]
            data = np.loadtxt(self.table, delimiter=",", skiprows=1, ndmin=2)
        except (OSError, ValueError) as exc:
            raise ParameterError("table", f"cannot read {self.table!r}: {exc}") from None
        names = [c.strip() for c in self.columns.split(",")]
        missing = [n for n in ["time", *names] if n not in header]
        if missing or len(names) != 3:
            raise ParameterError("columns", f"needs 'time' and three force columns in {self.table}, "
                                 f"missing {missing}")
        self.t_table = data[:, header.index("time")]
        self.F_table = data[:, [header.index(n) for n in names]]

    def compute_outputs(self) -> None:
        self.F_l[:] = [np.interp(self.time, self.t_table, self.F_table[:, j]) for j in range(3)]
