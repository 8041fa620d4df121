"""The fixed-step master algorithms behind one small interface: Gauss-Seidel and Jacobi (see engine.master).

``exchange_before`` runs before every instance steps from t_k, ``exchange_after`` once they all
have reached t_(k+1) (and once at t0); the transfers are batched get and set calls of the instances.
"""
from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any, ClassVar

import numpy as np

from hsi_cosim.engine.fmu import FmuInstance, ValueBuffers
from hsi_cosim.engine.graph import Visit

# The algorithms are given the co-simulation they run (engine.master.CoSimulation: its outputs y, setups,
# instances, output slices, connections and transfer()); typed Any here, which keeps the import one-way.
CoSimulation = Any


@dataclass(frozen=True)
class InputTransfer:
    """One batched fmi2SetReal: the inputs in ``buffers`` take the values y[sources]."""

    instance: FmuInstance
    sources: np.ndarray
    buffers: ValueBuffers

    def apply(self, y: np.ndarray) -> None:
        y.take(self.sources, out=self.buffers.view, mode="clip")  # the method: np.take costs 4x; clip: unbuffered
        self.instance.send(self.buffers)


@dataclass(frozen=True)
class OutputTransfer:
    """One batched fmi2GetReal: the instance's bound outputs go to y[targets]; with ``dy``, their derivatives
    (fmi2GetRealOutputDerivatives) to dy[targets]."""

    instance: FmuInstance
    targets: slice
    dy: np.ndarray | None = None

    def apply(self, y: np.ndarray) -> None:
        y[self.targets] = self.instance.get_outputs()
        if self.dy is not None:
            self.dy[self.targets] = self.instance.get_output_rates()


class Algorithm:
    """How variables are transferred around the doStep of the instances; see the module docstring.

    Point k is t_k = t0 + k h on the base step h. An instance whose step multiple m divides k
    communicates there; the schedules of the points 0 .. lcm(m) - 1 are planned once.
    """

    name: ClassVar[str]

    def __init__(self, sim: CoSimulation, plan: list[Visit], coupled: bool = True) -> None:
        self.y = sim.y
        self.order = list(dict.fromkeys(v.instance for v in plan))
        self.multiple = {n: sim.setups[n].multiple for n in self.order}
        self.period = math.lcm(*self.multiple.values())  # after it, every instance's points repeat
        rated = sim.rated_sources() if coupled else set()
        self.outputs = [OutputTransfer(sim.instances[n], sim.output_slice[n], sim.dy if n in rated else None)
                        for n in self.order]

    def at(self, k: int, n: str) -> bool:
        """Whether instance n communicates at point k."""
        return k % self.multiple[n] == 0

    def exchange_before(self, k: int) -> None:
        """Before the instances that communicate at point k step from t_k."""

    def exchange_after(self, k: int) -> None:
        """At point k (k = 0 once at t0; k + 1 after the steps from t_k): y holds the outputs there."""


class GaussSeidel(Algorithm):
    """The visits of the plan (graph.evaluation_plan): each one's early inputs, then the instance's outputs; the
    late inputs after the pass."""

    name = "gauss-seidel"

    def __init__(self, sim: CoSimulation, plan: list[Visit], coupled: bool = True) -> None:
        super().__init__(sim, plan, coupled)  # coupled: inputs follow their couplings (else held: initialization)
        reads = dict(zip(self.order, self.outputs))
        passes = [(v.instance, sim.transfer(v.instance, list(v.early), coupled), reads[v.instance]) for v in plan]
        early = {c for v in plan for c in v.early}
        late: list[tuple[str, InputTransfer]] = []
        for n in self.order:
            transfer = sim.transfer(n, [c for c in sim.connections if c.dst == n and c not in early], coupled)
            if transfer:
                late.append((n, transfer))
        self.schedule = [([(e, o) for n, e, o in passes if self.at(k, n)], [t for n, t in late if self.at(k, n)])
                         for k in range(self.period)]

    def exchange_after(self, k: int) -> None:
        y = self.y
        passes, late = self.schedule[k % self.period]
        for early, out in passes:
            if early:
                early.apply(y)
            out.apply(y)
        for transfer in late:
            transfer.apply(y)


class Jacobi(Algorithm):
    """Every input from the outputs held at t_k, then the instances step; then the outputs at t_(k+1)."""

    name = "jacobi"

    def __init__(self, sim: CoSimulation, plan: list[Visit], coupled: bool = True) -> None:
        super().__init__(sim, plan, coupled)  # coupled: inputs follow their couplings (else held: initialization)
        transfers = [(n, sim.transfer(n, [c for c in sim.connections if c.dst == n], coupled)) for n in self.order]
        self.inputs = [[t for n, t in transfers if t and self.at(k, n)] for k in range(self.period)]
        self.reads = [[o for n, o in zip(self.order, self.outputs) if self.at(k, n)] for k in range(self.period)]

    def exchange_before(self, k: int) -> None:
        for transfer in self.inputs[k % self.period]:
            transfer.apply(self.y)

    def exchange_after(self, k: int) -> None:
        for out in self.reads[k % self.period]:
            out.apply(self.y)


ALGORITHMS: dict[str, type[Algorithm]] = {a.name: a for a in (GaussSeidel, Jacobi)}
