"""A live run (``hsi-cosim live``): the scenario paced to the wall clock, with the live view and the operator's record.

The run is the usual one (:func:`hsi_cosim.studies.run.simulate`) with more
observers: the operator's force F_l recorded at every communication point (when
the scenario has a human role: operator.csv, which the playback FMU replays),
the live view (optional; with ``mouse`` the operator drags the human's target
in it), and last the pacer, so that their work is done before each wait.

Before the clock starts, an unpaced trial of the first TRIAL_STEPS steps measures what a step costs on this
machine; a live step it cannot keep (the median cost above the step's wall budget h/rtf) is refused then,
with the measured cost, before anything runs. A scenario with a hardware bridge (DeviceBridge, RosDevice,
RosSwarm) gets no trial: it would drive the device or the robots.
"""
from __future__ import annotations

import dataclasses
import statistics
import time
from pathlib import Path
from typing import TextIO

from hsi_cosim.engine.interrupt import Interruption
from hsi_cosim.engine.observers import Recorder
from hsi_cosim.engine.pacing import Pacer
from hsi_cosim.engine.results import write_csv
from hsi_cosim.engine.signals import Signal
from hsi_cosim.errors import InputError
from hsi_cosim.paper.system import PaperSystem
from hsi_cosim.scenario.loader import Scenario
from hsi_cosim.studies.run import RunResult, simulate


def operator_recorder(sc: Scenario) -> Recorder | None:
    """A recorder of the human's force F_l at every communication point, if the scenario has a human role."""
    human = sc.analysis.get("human")
    if human is None or "F_l" not in sc.setup(human).interface.vectors:
        return None
    return Recorder([Signal(human, e) for e in sc.setup(human).interface.vectors["F_l"]], sc.experiment.step)


TRIAL_STEPS = 300  # unpaced steps measured before a live run
TRIAL_SKIP = 20  # of which the first are not counted: imports, first kernel calls, caches


class _StepClock:
    """An observer that notes the wall clock at every communication point."""

    def on_start(self, view: object) -> None:
        self.times: list[float] = []

    def on_step(self, t: float, y: object) -> None:
        self.times.append(time.perf_counter())

    def on_finish(self, view: object, error: object) -> None:
        pass


def trial_step_cost(sc: Scenario, rtf: float) -> float | None:
    """The median wall time of a step in an unpaced run of the first TRIAL_STEPS steps (None: no trial, for a
    scenario that drives a device or robots, or is too short); raises InputError where it exceeds the budget h/rtf."""
    exp = sc.experiment
    steps = min(TRIAL_STEPS, exp.steps)
    if {"DeviceBridge", "RosDevice", "RosSwarm"} & set(sc.fmu_types.values()) or steps < TRIAL_SKIP + 10:
        return None
    trial = dataclasses.replace(sc, experiment=dataclasses.replace(
        exp, stop_time=min(exp.stop_time, exp.start_time + steps * exp.step)))
    clock = _StepClock()
    simulate(trial, extra_observers=[clock])
    times = clock.times[TRIAL_SKIP:]
    cost = statistics.median(b - a for a, b in zip(times, times[1:]))
    budget = exp.step / rtf
    if cost > budget:
        raise InputError("--step", f"{exp.step:g} s", f"a step costs {1e3 * cost:.3g} ms on this machine (median "
                         f"of {len(times) - 1} unpaced steps), above the {1e3 * budget:.3g} ms that real-time factor "
                         f"{rtf:g} allows: a larger --step or a smaller --rtf")
    return cost


def simulate_live(sc: Scenario, rtf: float = 1.0, stop_if_late: bool = False, status: TextIO | None = None,
                  view: bool = False, snapshot: Path | None = None, mouse: bool = False,
                  interruption: Interruption | None = None, stop_if_link_lost: bool = False,
                  storage: bool = False) -> tuple[RunResult, Recorder | None]:
    """The paced run (summary["live"] holds the pacing figures) and the operator's record (None without a human).

    Raises InputError, before the clock starts, for a step the machine measurably cannot keep (trial_step_cost).
    """
    cost = trial_step_cost(sc, rtf)
    if status is not None and cost is not None:
        print(f"hsi-cosim live: a step costs {1e3 * cost:.3g} ms unpaced (median of a trial), "
              f"{1e3 * sc.experiment.step / rtf:.3g} ms allowed", file=status, flush=True)
    pacer = Pacer(rtf, stop_if_late, status, realtime=True)
    observers: list = [pacer]
    manipulators: list = []
    if view or snapshot:
        from hsi_cosim.studies.live_view import LiveView

        system = PaperSystem.from_scenario(sc)
        if system is None:
            raise InputError(sc.source, "analysis", "the live view needs the roles master_arm, swarm_controller, swarm")
        if mouse:
            human = sc.analysis.get("human")
            if human is None or sc.fmu_types.get(human) != "HumanOperator":
                raise InputError(sc.source, "analysis.human", "--mouse drives a HumanOperator in the human role")
            sc.setup(human).start_values["target_source"] = "input"
        channels = [n for n, t in sc.fmu_types.items() if t == "NetworkChannel"]
        vectors = {s.name: s.interface.vectors for s in sc.instances}
        live_view = LiveView(system, vectors, pacer, snapshot, channels, mouse)
        observers.insert(0, live_view)
        if mouse:
            manipulators.append(live_view)  # the dragged target, set before each step
    operator = operator_recorder(sc)
    if operator is not None:
        observers.insert(0, operator)
    result = simulate(sc, extra_observers=observers, interruption=interruption, storage=storage,
                      stop_if_link_lost=stop_if_link_lost, link_status=status, manipulators=manipulators)
    result.summary["live"] = pacer.summary() | {"trial_step_cost_s": cost}
    if operator is not None:
        result.summary["live"]["operator_record"] = "operator.csv"
    return result, operator


def write_operator(operator: Recorder, out: Path) -> Path:
    """operator.csv: the operator's force at every point, for a replay through examples/hsi_force_playback.py."""
    out.mkdir(parents=True, exist_ok=True)
    times, values = operator.data()
    write_csv(out / "operator.csv", times, [str(s) for s in operator.signals], values)
    return out / "operator.csv"


def lateness_figure(live: dict, path: Path) -> Path:
    """fig_lateness.png: the histogram of the points' lateness (summary.json's), log scales, the thresholds."""
    import matplotlib

    matplotlib.use("Agg")
    import matplotlib.pyplot as plt
    import numpy as np

    hist = live["lateness_histogram"]
    edges = [1e-7 if e == 0.0 else e for e in hist["edges_s"][:-1]] + [max(1.0, 2 * live["max_lateness_s"])]
    counts = np.array(hist["counts"], dtype=float)
    fig, ax = plt.subplots(figsize=(6.0, 3.6))
    ax.stairs(np.where(counts > 0, counts, np.nan), 1e3 * np.array(edges), fill=True, alpha=0.7)
    ax.set_xscale("log")
    ax.set_yscale("log")
    ax.axvline(1e3 * live["late_threshold_s"], color="k", ls="--", lw=0.8, label="late beyond")
    ax.axvline(1e3 * live["p999_lateness_s"] if live["p999_lateness_s"] > 0 else 1e-4, color="C3", lw=0.8,
               label="p99.9")
    ax.set_xlabel("lateness of a communication point [ms]")
    ax.set_ylabel("points")
    ax.set_title(f"{live['deadline_misses']} of {live['points']} points late, worst "
                 f"{1e3 * live['max_lateness_s']:.2f} ms (first {live['warm_up_steps']} step untimed)", fontsize=9)
    ax.legend(fontsize=8)
    fig.tight_layout()
    fig.savefig(path, dpi=110)
    plt.close(fig)
    return path
