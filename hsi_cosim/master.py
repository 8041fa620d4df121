"""The fixed-step master algorithm, on FMPy's low-level API.

Semantics, for communication points t_k = t0 + k h:

Gauss-Seidel (default). At t_k the instances are visited in dependency order
(``graph.evaluation_order``): each gets its inputs from outputs already
computed at t_k (one batched fmi2SetReal), then returns its outputs at t_k (one
batched fmi2GetReal). Inputs that feed no output directly and whose source is
visited later (e.g. the torque into a plant) are set after the pass. Then every
instance steps from t_k to t_k + h. So a controller's output at t_k is computed
from its inputs at t_k: no extra step of latency.

Jacobi (as libcosim). After every instance has stepped to t_k, all outputs
are read, then all inputs are set from them and every instance steps. An
output with direct feedthrough read at t_k was therefore computed from the
inputs of t_(k-1): each feedthrough hop adds one step of latency.

Initialization. All instances are instantiated, parameters and start values
set, and Initialization Mode entered; the outputs are then propagated once in
the order given by the InitialUnknowns dependencies, and Initialization Mode
exited. Observers see t0 and each t_k; they, not this loop, record, report
progress and compute metrics.
"""
from __future__ import annotations

import time as _time
from dataclasses import dataclass, field
from typing import Protocol

import numpy as np

from hsi_cosim.errors import SimulationError
from hsi_cosim.fmu import FmuInstance, open_instance, output_dependencies
from hsi_cosim.graph import Connection, evaluation_order

ALGORITHMS = ("gauss-seidel", "jacobi")


@dataclass
class InstanceSetup:
    """An FMU instance of a system: its FMU file and its parameter and start values (scalar names)."""

    name: str
    path: str
    start_values: dict[str, float | str] = field(default_factory=dict)


@dataclass
class Experiment:
    start_time: float
    stop_time: float
    step: float
    algorithm: str = "gauss-seidel"

    @property
    def steps(self) -> int:
        return int(round((self.stop_time - self.start_time) / self.step))


class Observer(Protocol):
    """Hooks called by the master; ``y`` is the vector of all outputs read this step."""

    def on_start(self, sim: CoSimulation) -> None: ...

    def on_step(self, t: float, y: np.ndarray) -> None: ...

    def on_finish(self, sim: CoSimulation, error: SimulationError | None) -> None: ...


@dataclass
class RunInfo:
    steps: int = 0
    time: float = 0.0
    wall_time_s: float = 0.0
    error: SimulationError | None = None

    @property
    def partial(self) -> bool:
        return self.error is not None


class CoSimulation:
    """A system of FMU instances and connections, run with a fixed communication step.

    ``observe`` lists extra (instance, scalar output) pairs to read every step.
    """

    def __init__(self, instances: list[InstanceSetup], connections: list[Connection], experiment: Experiment,
                 observe: list[tuple[str, str]] = ()) -> None:
        if experiment.algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm must be one of {ALGORITHMS}, got {experiment.algorithm!r}")
        self.setups = {s.name: s for s in instances}
        self.connections = list(connections)
        self.experiment = experiment
        names = list(self.setups)
        self.dependencies = {n: output_dependencies(self.setups[n].path) for n in names}
        self.initial_dependencies = {n: output_dependencies(self.setups[n].path, initial=True) for n in names}
        self.order = evaluation_order(names, self.connections, self.dependencies)
        self.initial_order = evaluation_order(names, self.connections, self.initial_dependencies)
        # Outputs read per instance: connected sources and observed signals, in a fixed layout.
        wanted: dict[str, list[str]] = {n: [] for n in names}
        for inst, var in [(c.src, c.src_var) for c in self.connections] + list(observe):
            if var not in wanted[inst]:
                wanted[inst].append(var)
        self.outputs = wanted
        self.index: dict[str, int] = {}
        for n in names:
            for var in wanted[n]:
                self.index[f"{n}.{var}"] = len(self.index)
        self.y = np.zeros(len(self.index))
        self.run_info = RunInfo()
        self.instances: dict[str, FmuInstance] = {}

    # ---- set-up -----------------------------------------------------------------------
    def _input_plan(self, inst: FmuInstance, conns: list[Connection]) -> tuple | None:
        if not conns:
            return None
        src = np.array([self.index[f"{c.src}.{c.src_var}"] for c in conns], dtype=np.intp)
        return inst, src, inst.subset([c.dst_var for c in conns])

    def _plans(self, order: list[str]) -> tuple[list, list]:
        """(pass, late): per instance in order, early inputs and outputs; then the late inputs."""
        pos = {n: i for i, n in enumerate(order)}
        passes, late = [], []
        offset = 0
        slices = {}
        for n in self.setups:
            slices[n] = slice(offset, offset + len(self.outputs[n]))
            offset += len(self.outputs[n])
        for n in order:
            inst = self.instances[n]
            conns = [c for c in self.connections if c.dst == n]
            early = [c for c in conns if pos[c.src] < pos[n]]
            passes.append((inst, self._input_plan(inst, early), slices[n]))
            plan = self._input_plan(inst, [c for c in conns if pos[c.src] >= pos[n]])
            if plan:
                late.append(plan)
        return passes, late

    def _sweep(self, passes: list, late: list) -> None:
        y = self.y
        for inst, early, out in passes:
            if early:
                inst.set_inputs(y[early[1]], early[2])
            y[out] = inst.get_outputs()
        for inst, src, buf in late:
            inst.set_inputs(y[src], buf)

    def _check_finite(self, t: float) -> None:
        if not np.all(np.isfinite(self.y)):
            bad = [name for name, i in self.index.items() if not np.isfinite(self.y[i])]
            inst = bad[0].split(".", 1)[0]
            raise SimulationError(inst, t, f"non-finite output {', '.join(bad[:4])}")

    def initialize(self) -> None:
        exp = self.experiment
        for n, setup in self.setups.items():
            self.instances[n] = inst = open_instance(n, setup.path)
            inputs = [c.dst_var for c in self.connections if c.dst == n]
            inst.bind(inputs, self.outputs[n])
            inst.instantiate(exp.start_time, exp.stop_time)
            inst.set_start_values(setup.start_values)
        for inst in self.instances.values():
            inst.enter_initialization()
        self._sweep(*self._plans(self.initial_order))
        for inst in self.instances.values():
            inst.exit_initialization()

    def _exchange(self, algorithm: str) -> tuple:
        """(before, after): the variable transfers around the doStep of every instance."""
        passes, late = self._plans(self.order)
        if algorithm == "gauss-seidel":
            return (lambda: None), (lambda: self._sweep(passes, late))
        inputs = [self._input_plan(inst, [c for c in self.connections if c.dst == inst.name])
                  for inst, _, _ in passes]
        inputs = [p for p in inputs if p]
        y = self.y

        def before() -> None:  # every input from the outputs read at this point
            for inst, src, buf in inputs:
                inst.set_inputs(y[src], buf)

        def after() -> None:  # every output, computed from the inputs of the previous point
            for inst, _, out in passes:
                y[out] = inst.get_outputs()

        return before, after

    # ---- the time loop ------------------------------------------------------------------
    def run(self, observers: list[Observer] = ()) -> RunInfo:
        """Initialize, step to the stop time, terminate. Failures end up in RunInfo.error."""
        exp, info = self.experiment, self.run_info
        wall0 = _time.perf_counter()
        t = exp.start_time
        started: list[Observer] = []
        try:
            self.initialize()
            for obs in observers:
                obs.on_start(self)
                started.append(obs)
            insts = list(self.instances.values())
            h, t0, steps = exp.step, exp.start_time, exp.steps
            before, after = self._exchange(exp.algorithm)
            after()  # the outputs at t0
            self._check_finite(t)
            for obs in observers:
                obs.on_step(t, self.y)
            for k in range(steps):
                before()
                for inst in insts:
                    inst.do_step(t, h)
                t = t0 + (k + 1) * h
                after()
                self._check_finite(t)
                info.steps, info.time = k + 1, t
                for obs in observers:
                    obs.on_step(t, self.y)
        except SimulationError as exc:
            info.error = exc
        finally:
            for inst in self.instances.values():
                inst.close()
            info.wall_time_s = _time.perf_counter() - wall0
        for obs in started:
            obs.on_finish(self, info.error)
        return info
