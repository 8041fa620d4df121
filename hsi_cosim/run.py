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


def simulate(sc: Scenario, progress: bool = False, extra_observers: list[Observer] = ()) -> RunResult:
    """Run a scenario and compute its summary (no files)."""
    paths = {s.name: s.path for s in sc.instances}
    roles = analysis.HumanSwarmRoles.from_scenario(sc)
    record = list(sc.record)
    extremes = None
    if roles:
        record += [s for s in roles.recorded({n: vectors(p) for n, p in paths.items()}) if s not in record]
        extremes = analysis.Extremes(roles.minimum_signals(vectors(paths[roles.swarm_controller])))
    recorder = Recorder(record, sc.output_interval)
    observe = record + ([tuple(s.split(".", 1)) for s in extremes.signals] if extremes else [])
    sim = CoSimulation(sc.instances, sc.connections, sc.experiment, observe=observe)
    observers: list[Observer] = [recorder, *([extremes] if extremes else []), *extra_observers]
    if progress:
        observers.append(Progress())
    info = sim.run(observers)
    times, values = recorder.data()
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
        summary.update(analysis.summary_metrics(roles, times, recorder.columns, values, extremes, exp.stop_time))
        summary["paper_checks"] = analysis.paper_checks(summary)
    return RunResult(info, summary, times, recorder.columns, values)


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
