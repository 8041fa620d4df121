"""One run of a scenario: the co-simulation with its observers, then the result files."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any

import numpy as np

from hsi_cosim import analysis
from hsi_cosim.fmu import vectors
from hsi_cosim.master import CoSimulation, Observer, RunInfo
from hsi_cosim.observers import Progress, Recorder
from hsi_cosim.results import write_csv, write_json
from hsi_cosim.scenario import Scenario


@dataclass
class RunResult:
    info: RunInfo
    summary: dict[str, Any]
    times: np.ndarray
    columns: list[str]
    values: np.ndarray


def simulate(sc: Scenario, progress: bool = False, extra_observers: list[Observer] = (),
             storage: bool = False) -> RunResult:
    """Run a scenario and compute its summary (no files); storage=True adds V and W of eq. (14)/(19)."""
    vecs = {s.name: vectors(s.path) for s in sc.instances}
    roles = analysis.HumanSwarmRoles.from_scenario(sc)
    record = list(sc.record)
    extremes = None
    if roles:
        record += [s for s in roles.recorded(vecs) if s not in record]
        extremes = analysis.Extremes(roles.minimum_signals(vecs[roles.swarm_controller]))
    recorder = Recorder(record, sc.output_interval)
    observe = record + ([tuple(s.split(".", 1)) for s in extremes.signals] if extremes else [])
    storage_obs = None
    if storage:
        from hsi_cosim.storage import StorageObserver

        storage_obs = StorageObserver(sc)
        observe += storage_obs.signals(vecs)
        extra_observers = [*extra_observers, storage_obs]
    sim = CoSimulation(sc.instances, sc.connections, sc.experiment, observe=observe)
    observers: list[Observer] = [recorder, *([extremes] if extremes else []), *extra_observers]
    if progress:
        observers.append(Progress())
    info = sim.run(observers)
    times, values = recorder.data()
    columns = list(recorder.columns)
    if storage_obs is not None and len(storage_obs.times) == len(times):
        values = np.column_stack([values, storage_obs.V, storage_obs.W])
        columns += ["storage.V", "storage.W"]
    exp = sc.experiment
    simulated = info.time - exp.start_time
    summary: dict[str, Any] = {
        "scenario": sc.name,
        "algorithm": exp.algorithm,
        "communication_step_s": exp.step,
        "start_time": exp.start_time,
        "stop_time": exp.stop_time,
        "time_reached": info.time,
        "steps": info.steps,
        "wall_time_s": info.wall_time_s,
        "real_time_factor": simulated / info.wall_time_s if info.wall_time_s > 0 else None,
        "partial": info.partial,
        "error": str(info.error) if info.error else None,
    }
    if roles and len(times):
        summary.update(analysis.summary_metrics(roles, times, columns, values, extremes.minimum, exp.stop_time))
        summary["paper_checks"] = analysis.paper_checks(summary)
    if storage_obs is not None and storage_obs.V:
        V0, rise = storage_obs.V[0], storage_obs.max_rise
        summary["storage"] = {"V_initial": V0, "V_final": storage_obs.V[-1], "W_final": storage_obs.W[-1],
                              "max_rise_V": rise["V"], "max_rise_W": rise["W"],
                              "max_rise_V_relative": rise["V"] / V0, "max_rise_W_relative": rise["W"] / V0}
    return RunResult(info, summary, times, columns, values)


def write_outputs(sc: Scenario, result: RunResult, out: Path, plots: bool = True) -> list[Path]:
    """results.csv, summary.json and (for a human-swarm scenario) the paper's figures."""
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "results.csv", result.times, result.columns, result.values)
    write_json(out / "summary.json", result.summary)
    files = [out / "results.csv", out / "summary.json"]
    roles = analysis.HumanSwarmRoles.from_scenario(sc)
    if plots and roles and len(result.times) > 1:
        from hsi_cosim.figures import paper_figures

        files += paper_figures(roles, result.times, result.columns, result.values, out)
    return files


def reference(sc: Scenario, h: float) -> RunResult:
    """The monolithic reference of a human-swarm scenario, with the same columns and summary as simulate()."""
    from hsi_cosim.reference import available, simulate_reference

    roles = analysis.HumanSwarmRoles.from_scenario(sc)
    vecs = {s.name: vectors(s.path) for s in sc.instances}
    record = list(sc.record) + [s for s in roles.recorded(vecs) if s not in sc.record]
    columns = available(sc, [f"{i}.{v}" for i, v in record])
    minimum = roles.minimum_signals(vecs[roles.swarm_controller])
    info, times, values, minima = simulate_reference(sc, h, columns, sc.output_interval, minimum)
    exp = sc.experiment
    summary: dict[str, Any] = {
        "scenario": sc.name, "algorithm": "monolithic RK4", "reference_step_s": h, "start_time": exp.start_time,
        "stop_time": exp.stop_time, "time_reached": info.time, "steps": info.steps,
        "wall_time_s": info.wall_time_s, "real_time_factor": (info.time - exp.start_time) / info.wall_time_s,
        "partial": info.partial, "error": str(info.error) if info.error else None,
        "communication_step_s": None,
    }
    if len(times):
        summary.update(analysis.summary_metrics(roles, times, columns, values, minima, exp.stop_time))
        summary["paper_checks"] = analysis.paper_checks(summary)
    return RunResult(info, summary, times, columns, values)
