"""The fixed-step master algorithm, on FMPy's low-level API.

Semantics, for communication points t_k = t0 + k h:

The algorithms are classes (``engine.algorithms``) behind one small interface (:class:`Algorithm`):
``exchange_before`` runs before every instance steps from t_k, ``exchange_after``
once they all have reached t_(k+1) (and once at t0).

Gauss-Seidel (default, :class:`GaussSeidel`). At t_k the instances are visited
in dependency order (``graph.evaluation_plan``): each gets its inputs from outputs already
computed at t_k (one batched fmi2SetReal), then returns its outputs at t_k (one
batched fmi2GetReal). Inputs that feed no output directly and whose source is
visited later (e.g. the torque into a plant) are set after the pass. Then every
instance steps from t_k to t_k + h. So a controller's output at t_k is computed
from its inputs at t_k: no extra step of latency.

Jacobi (as libcosim, :class:`Jacobi`). After every instance has stepped to t_k, all outputs
are read, then all inputs are set from them and every instance steps. An
output with direct feedthrough read at t_k was therefore computed from the
inputs of t_(k-1): each feedthrough hop adds one step of latency.

Multi-rate. Each instance has a step that is a whole multiple m of the base
step h (InstanceSetup.multiple; libcosim calls it decimation). Its
communication points are the base points t_k with m dividing k: there it
exchanges (as above, among the instances communicating at t_k) and steps by
m h; between them its outputs are held at their last values, and its inputs
are not set. With every m = 1 this is the single-rate algorithm above.

Initialization. All instances are instantiated, parameters and start values
set, and Initialization Mode entered; the outputs are then propagated once in
the order given by the InitialUnknowns dependencies, and Initialization Mode
exited. Observers see t0 and each t_k; they, not this loop, record, report
progress and compute metrics.
"""
from __future__ import annotations

import time as _time
import warnings
from collections.abc import Callable, Mapping
from dataclasses import dataclass, field
from pathlib import Path
from types import MappingProxyType
from typing import Protocol

import numpy as np

from hsi_cosim.engine.algorithms import ALGORITHMS, Algorithm, GaussSeidel, InputTransfer
from hsi_cosim.engine.coupling import CoupledTransfer, LinearTransfer
from hsi_cosim.engine.fmu import FmuInstance, FmuInterface, interface, open_instance
from hsi_cosim.engine.graph import Connection, evaluation_plan
from hsi_cosim.engine.interrupt import Interruption
from hsi_cosim.engine.signals import Signal
from hsi_cosim.errors import SimulationError


@dataclass
class InstanceSetup:
    """An FMU instance of a system: its FMU file and its parameter and start values (scalar names)."""

    name: str
    path: str
    start_values: dict[str, float | str] = field(default_factory=dict)
    multiple: int = 1  # its communication step, in base steps (libcosim: decimation)

    @property
    def interface(self) -> FmuInterface:
        """The FMU's declared interface (read once per file)."""
        return interface(self.path)


@dataclass
class Experiment:
    """The run's times, communication step and algorithm, and the interval at which results are kept
    (None: every step)."""

    start_time: float
    stop_time: float
    step: float
    algorithm: str = "gauss-seidel"
    output_interval: float | None = None

    @property
    def interval(self) -> float:
        """The output interval in seconds (the step when none is given)."""
        return self.step if self.output_interval is None else self.output_interval

    @property
    def steps(self) -> int:
        return int(round((self.stop_time - self.start_time) / self.step))


class RunView:
    """What observers and manipulators see of a running co-simulation (after libcosim's observer and
    manipulator): the experiment, where each observed signal lies in the output vector ``y``, a request to
    end the run, (for manipulators) setters of inputs, and ``conditions``: what an observer found that
    explains how the run goes (a flooded device link, by the observer's name), for the others to name."""

    def __init__(self, sim: CoSimulation, stop: Interruption) -> None:
        self.experiment = sim.experiment
        self.index: Mapping[Signal, int] = MappingProxyType(sim.index)
        self._sim, self._stop = sim, stop
        self.conditions: dict[str, str] = {}

    def indices(self, signals: list[Signal]) -> np.ndarray:
        """The positions of ``signals`` in y (each must be observed: an output read every step)."""
        return np.array([self.index[s] for s in signals], dtype=np.intp)

    def values(self, signals: list[Signal]) -> np.ndarray:
        """The signals' values at the last communication point (a copy)."""
        return self._sim.y[self.indices(signals)]

    def stop(self, instance: str, t: float, cause: str) -> None:
        """End the run as failed at the next communication point (its results up to there are kept)."""
        self._stop.fail(SimulationError(instance, t, cause))

    def input_setter(self, instance: str, variables: list[str]) -> Callable[[np.ndarray], None]:
        """A function setting these Real inputs of an instance (one batched set a call)."""
        inst = self._sim.instances[instance]
        buf = inst.buffers(variables)
        return lambda values: inst.set_inputs(values, buf)


class Observer(Protocol):
    """Hooks called by the master; ``y`` is the vector of all outputs read this step."""

    def on_start(self, view: RunView) -> None: ...

    def on_step(self, t: float, y: np.ndarray) -> None: ...

    def on_finish(self, view: RunView, error: SimulationError | None) -> None: ...


class Manipulator(Protocol):
    """Sets inputs between steps: ``before_step(t)`` runs before the instances step from t (after the observers
    have seen t), with the setters of :meth:`RunView.input_setter` taken in ``on_start``."""

    def on_start(self, view: RunView) -> None: ...

    def before_step(self, t: float) -> None: ...


@dataclass
class RunInfo:
    steps: int = 0
    time: float = 0.0
    wall_time_s: float = 0.0
    error: SimulationError | None = None
    interrupted: str | None = None  # the signal that stopped the run early
    warnings: list[str] = field(default_factory=list)  # Python warnings raised during the run (FMU code included)

    @property
    def partial(self) -> bool:
        return self.error is not None or self.interrupted is not None


class CoSimulation:
    """A system of FMU instances and connections, run with a fixed communication step.

    ``observe`` lists extra scalar outputs to read every step.
    """

    def __init__(self, instances: list[InstanceSetup], connections: list[Connection], experiment: Experiment,
                 observe: list[Signal] = ()) -> None:
        if experiment.algorithm not in ALGORITHMS:
            raise ValueError(f"algorithm must be one of {tuple(ALGORITHMS)}, got {experiment.algorithm!r}")
        self.setups = {s.name: s for s in instances}
        self.connections = list(connections)
        self.experiment = experiment
        names = list(self.setups)
        self.dependencies = {n: self.setups[n].interface.dependencies for n in names}
        self.initial_dependencies = {n: self.setups[n].interface.initial_dependencies for n in names}
        self.plan = evaluation_plan(names, self.connections, self.dependencies)
        self.initial_plan = evaluation_plan(names, self.connections, self.initial_dependencies)
        # Outputs read per instance: connected sources and observed signals, in a fixed layout.
        wanted: dict[str, list[str]] = {n: [] for n in names}
        for sig in [c.source for c in self.connections] + list(observe):
            if sig.variable not in wanted[sig.instance]:
                wanted[sig.instance].append(sig.variable)
        self.outputs = wanted
        self.index: dict[Signal, int] = {}
        self.output_slice: dict[str, slice] = {}
        for n in names:
            first = len(self.index)
            for var in wanted[n]:
                self.index[Signal(n, var)] = len(self.index)
            self.output_slice[n] = slice(first, len(self.index))
        # y and dy (d/dt of y, where the FMU gives it and a coupled input uses it) in one array, so that a
        # transfer gathers values and derivatives at once (coupling.LinearTransfer)
        self.y_dy = np.zeros(2 * len(self.index))
        self.y, self.dy = self.y_dy[:len(self.index)], self.y_dy[len(self.index):]
        self.run_info = RunInfo()
        self.instances: dict[str, FmuInstance] = {}

    def __enter__(self) -> CoSimulation:
        return self

    def __exit__(self, *exc: object) -> None:
        self.close()

    def close(self) -> None:
        """Terminate and free every instance (run does it at its end; for a co-simulation only initialized)."""
        for inst in self.instances.values():
            inst.close()

    # ---- set-up -----------------------------------------------------------------------
    def transfer(self, name: str, conns: list[Connection], coupled: bool = True
                 ) -> InputTransfer | CoupledTransfer | LinearTransfer | None:
        """The batched transfer into instance ``name`` of the given connections (None for none); with
        ``coupled``, following their coupling orders (engine.coupling), else held."""
        if not conns:
            return None
        inst = self.instances[name]
        sources = np.array([self.index[c.source] for c in conns], dtype=np.intp)
        names = [c.target.variable for c in conns]
        if not coupled or not inst.interpolates or all(c.coupling == "hold" for c in conns):
            return InputTransfer(inst, sources, inst.buffers(names))  # without input derivatives: u_k, held
        rated, step = self.rated_sources(), self.experiment.step * self.setups[name].multiple
        derived = np.array([c.src in rated for c in conns], dtype=bool)
        if all(c.coupling == "linear" for c in conns):
            return LinearTransfer(inst, sources, names, step, self.y_dy, derived)
        return CoupledTransfer(inst, sources, names, [c.coupling for c in conns], step, self.dy, derived)

    def rated_sources(self) -> set[str]:
        """The instances whose output derivatives (maxOutputDerivativeOrder) a coupled input takes, instead of
        differences of past points: the sources of extrapolated connections into FMUs that interpolate."""
        return {c.src for c in self.connections if c.coupling != "hold" and self.instances[c.dst].interpolates
                and self.instances[c.src].output_derivative_order >= 1}

    def _report_non_finite(self, t: float) -> None:
        bad = [sig for sig, i in self.index.items() if not np.isfinite(self.y[i])]
        raise SimulationError(bad[0].instance, t, f"non-finite output {', '.join(map(str, bad[:4]))}")

    def initialize(self) -> None:
        exp = self.experiment
        for n, setup in self.setups.items():
            self.instances[n] = inst = open_instance(n, setup.path)
            inst.bind([c.target.variable for c in self.connections if c.dst == n], self.outputs[n])
            inst.instantiate(exp.start_time, exp.stop_time)
            inst.set_start_values(setup.start_values)
        for inst in self.instances.values():
            inst.enter_initialization()
        GaussSeidel(self, self.initial_plan, coupled=False).exchange_after(0)  # outputs in InitialUnknowns order
        for inst in self.instances.values():
            inst.exit_initialization()

    # ---- the time loop ------------------------------------------------------------------
    def run(self, observers: list[Observer] = (), interruption: Interruption | None = None,
            manipulators: list[Manipulator] = ()) -> RunInfo:
        """Initialize, step to the stop time, terminate. Failures end up in RunInfo.error.

        A stop requested in ``interruption`` (a signal, or a failure an observer asked for through
        RunView.stop) ends the run at the next communication point (RunInfo.interrupted, or RunInfo.error);
        everything observed until then is kept. ``manipulators`` set inputs before each step.
        """
        stop = interruption or Interruption()
        with warnings.catch_warnings(record=True) as caught:
            warnings.simplefilter("default")  # each distinct warning once, instead of printed amid the run
            info = self._run(observers, manipulators, stop)
        info.warnings = [f"{w.category.__name__}: {w.message} ({Path(w.filename).name}:{w.lineno})" for w in caught]
        if info.error is not None and info.warnings:  # e.g. numpy's overflow that led to the failure
            e = info.error
            info.error = SimulationError(e.instance, e.time, f"{e.cause}; warnings before it: "
                                                             f"{'; '.join(info.warnings[:3])}")
        return info

    def _run(self, observers: list[Observer], manipulators: list[Manipulator], stop: Interruption) -> RunInfo:
        exp, info = self.experiment, self.run_info
        wall0 = _time.perf_counter()
        t = exp.start_time
        started: list[Observer] = []
        view = RunView(self, stop)
        try:
            self.initialize()
            for obs in observers:
                obs.on_start(view)
                started.append(obs)
            for manipulator in manipulators:
                manipulator.on_start(view)
            h, t0, steps = exp.step, exp.start_time, exp.steps
            algorithm = ALGORITHMS[exp.algorithm](self, self.plan)
            period = algorithm.period
            stepping = [[(inst, algorithm.multiple[n] * h) for n, inst in self.instances.items() if algorithm.at(k, n)]
                        for k in range(period)]
            algorithm.exchange_after(0)  # the outputs at t0
            if not np.isfinite(self.y).all():
                self._report_non_finite(t)
            for obs in observers:
                obs.on_step(t, self.y)
            overridden = type(algorithm).exchange_before is not Algorithm.exchange_before
            before = algorithm.exchange_before if overridden else None  # Gauss-Seidel: nothing to call
            y = self.y
            for k in range(steps):
                if stop.requested:
                    info.interrupted = stop.name if stop.failure is None else None
                    break
                for manipulator in manipulators:
                    manipulator.before_step(t)
                if before:
                    before(k)
                for inst, step in stepping[k % period]:
                    inst.do_step(t, step)
                t = t0 + (k + 1) * h
                algorithm.exchange_after(k + 1)
                if not np.isfinite(y).all():  # the array method: np.all() costs twice as much per step
                    self._report_non_finite(t)
                info.steps, info.time = k + 1, t
                for obs in observers:
                    obs.on_step(t, y)
            if stop.failure is not None:  # asked for by an observer, at the last point seen
                info.error = stop.failure
        except SimulationError as exc:
            info.error = exc
        finally:
            self.close()
            info.wall_time_s = _time.perf_counter() - wall0
        for obs in started:
            obs.on_finish(view, info.error)
        return info
