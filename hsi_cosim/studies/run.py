"""One run of a scenario: the co-simulation with its observers, then the result files."""
from __future__ import annotations

from dataclasses import dataclass
from pathlib import Path
from typing import Any, TextIO

import numpy as np

from hsi_cosim.engine.interrupt import Interruption
from hsi_cosim.engine.master import CoSimulation, Manipulator, Observer, RunInfo
from hsi_cosim.engine.observers import Progress, Recorder
from hsi_cosim.engine.results import write_csv, write_json
from hsi_cosim.engine.signals import Signal
from hsi_cosim.paper import analysis
from hsi_cosim.paper.couplings import coupling_warnings
from hsi_cosim.paper.storage import StorageObserver
from hsi_cosim.paper.system import PaperSystem
from hsi_cosim.scenario.loader import Scenario
from hsi_cosim.studies.device_link import KINDS, DeviceLink

# Every file a run writes into its output folder (results, summary, the operator's record, the figures).
RESULT_FILES = ("results.csv", "summary.json", "operator.csv", "fig3_task_functions.png", "fig4_tracking_errors.png",
                "fig5_snapshots.png", "fig6_obstacle_distances.png", "fig_storage.png")


@dataclass
class RunResult:
    info: RunInfo
    summary: dict[str, Any]
    times: np.ndarray
    signals: list[Signal]
    values: np.ndarray
    system: PaperSystem | None = None
    trajectory: analysis.Trajectory | None = None  # the paper's signals, for the metrics and figures

    @property
    def columns(self) -> list[str]:
        """The results.csv column names of the signals."""
        return [str(s) for s in self.signals]


def _vectors(sc: Scenario) -> dict[str, dict[str, list[str]]]:
    return {s.name: s.interface.vectors for s in sc.instances}


def _header(sc: Scenario, info: RunInfo, algorithm: str) -> dict[str, Any]:
    exp = sc.experiment
    simulated = info.time - exp.start_time
    return {
        "scenario": sc.name,
        "algorithm": algorithm,
        "communication_step_s": exp.step,
        "start_time": exp.start_time,
        "stop_time": exp.stop_time,
        "time_reached": info.time,
        "steps": info.steps,
        "wall_time_s": info.wall_time_s,
        "real_time_factor": simulated / info.wall_time_s if info.wall_time_s > 0 else None,
        "partial": info.partial,
        "interrupted": info.interrupted is not None,
        "interrupt_signal": info.interrupted,
        "error": str(info.error) if info.error else None,
        "warnings": coupling_warnings(sc) + info.warnings,
    }


def _metrics(summary: dict[str, Any], sc: Scenario, system: PaperSystem | None, times: np.ndarray,
             signals: list[Signal], values: np.ndarray, minima: np.ndarray) -> analysis.Trajectory | None:
    """The paper's metrics, and the trajectory they and the figures share; the checks only for a complete run
    with the human's schedule they are made for (a check the scenario declares not applicable: None)."""
    if system is None or not len(times):
        return None
    trajectory = analysis.Trajectory.of(system, times, signals, values)
    summary.update(analysis.summary_metrics(system, trajectory, minima, sc.experiment.stop_time))
    if system.segments and not summary["partial"]:
        checks = analysis.paper_checks(summary)
        summary["paper_checks"] = {k: None if k in sc.not_applicable else ok for k, ok in checks.items()}
        if sc.not_applicable:
            summary["paper_checks_not_applicable"] = dict(sc.not_applicable)
    return trajectory


def simulate(sc: Scenario, progress: bool = False, extra_observers: list[Observer] = (),
             storage: bool = False, interruption: Interruption | None = None,
             stop_if_link_lost: bool = False, link_status: TextIO | None = None,
             manipulators: list[Manipulator] = ()) -> RunResult:
    """Run a scenario and compute its summary (no files); storage=True adds V and W of eq. (14)/(19).

    A signal recorded in ``interruption`` ends the run early with what was computed (partial), and so does a
    lost device link with ``stop_if_link_lost``. An extra observer with a list ``signals`` has them read at
    every step; ``manipulators`` set inputs before each step. ``link_status`` (a stream) is told the device
    links' health during the run.
    """
    vecs = _vectors(sc)
    system = PaperSystem.from_scenario(sc)
    record = list(sc.record)
    extremes = None
    if system:
        known = set(record)  # membership by hash: a large swarm records thousands of signals
        record += [s for s in analysis.recorded(system, vecs) if s not in known]
        extremes = analysis.Extremes(analysis.minimum_signals(system, vecs))
    recorder = Recorder(record, sc.experiment.interval)
    observe = record + (list(extremes.signals) if extremes else [])
    observed = set(observe)
    observe += [s for obs in extra_observers if isinstance(getattr(obs, "signals", None), list)
                for s in obs.signals if s not in observed]
    storage_obs = None
    if storage:
        what = "the storage functional (14)"
        storage_obs = StorageObserver(system or PaperSystem.required(sc, what), sc.experiment.interval)
        observe += storage_obs.signals(vecs)
        extra_observers = [*extra_observers, storage_obs]
    channels = analysis.ChannelStatistics([n for n, t in sc.fmu_types.items() if t == "NetworkChannel"])
    observe += channels.signals
    links = {kind.fmu_type: DeviceLink(names, stop_if_link_lost, link_status, kind) for kind in KINDS
             if (names := [n for n, t in sc.fmu_types.items() if t == kind.fmu_type])}
    observe += [s for link in links.values() for s in link.signals]
    sim = CoSimulation(sc.instances, sc.connections, sc.experiment, observe=observe)
    observers: list[Observer] = [recorder, *([extremes] if extremes else []), *extra_observers]
    if channels.channels:
        observers.append(channels)
    observers += links.values()
    if progress:
        observers.append(Progress())
    info = sim.run(observers, interruption, manipulators)
    times, values = recorder.data()
    signals = list(recorder.signals)
    if storage_obs is not None:
        values = np.column_stack([values, storage_obs.data()[1]])  # the same sampling rule: the same times
        signals += list(StorageObserver.COLUMNS)
    summary = _header(sc, info, sc.experiment.algorithm)
    trajectory = _metrics(summary, sc, system, times, signals, values, extremes.minimum if extremes else None)
    if channels.channels:
        summary["channels"] = channels.summary()
    for kind in KINDS:
        if (link := links.get(kind.fmu_type)) is not None:
            summary[kind.key] = link.summary()
            if link.floods:
                summary[f"{kind.key}_floods"] = link.floods
    if storage_obs is not None and len(times):
        summary["storage"] = _storage_summary(values[:, -3:], storage_obs.max_rise)
    return RunResult(info, summary, times, signals, values, system, trajectory)


def _storage_summary(VWE: np.ndarray, rise: dict[str, float]) -> dict[str, float]:
    """summary.json "storage": V of eq. (14), W of (19) and the supplied energy E, with their largest rises."""
    V, W, E = VWE[:, 0], VWE[:, 1], VWE[:, 2]
    return {"V_initial": V[0], "V_final": V[-1], "V_max": V.max(), "W_final": W[-1], "E_final": E[-1],
            "E_max": E.max(), "max_rise_V": rise["V"], "max_rise_W": rise["W"],
            "max_rise_V_relative": rise["V"] / V[0], "max_rise_W_relative": rise["W"] / V[0]}


def summary_table(s: dict[str, Any]) -> list[tuple[str, str]]:
    """The summary of a run (summary.json) as the rows of the table the command line prints."""
    rows = [("scenario", s["scenario"]), ("algorithm", s["algorithm"]),
            ("step [s]", f"{s['communication_step_s'] or s.get('reference_step_s'):g}"), ("steps", s["steps"]),
            ("wall time [s]", f"{s['wall_time_s']:.2f}"),
            ("real-time factor", f"{s['real_time_factor']:.2f}" if s["real_time_factor"] else "-"),
            ("partial", s["partial"])]
    if "tracking_error_final" in s:
        rows.append(("alpha X_l - X_r at stop", ", ".join(f"{e:+.4f}" for e in s["tracking_error_final"])))
        for t, e in s["tracking_error_at"].items():
            rows.append((f"  at t = {t} s", ", ".join(f"{x:+.4f}" for x in e)))
        for o in s["min_obstacle_distance"]:
            rows.append((f"min dist to obstacle {o['centre']}", f"{o['min_distance']:.3f} "
                         f"(r_o = {o['r_o']:g}, R_o = {o['R_o']:g})"))
        rows.append(("min inter-robot distance",
                     f"{s['min_inter_robot_distance']:.3f} (r = {s['collision_radius']:g})"))
        why = s.get("paper_checks_not_applicable", {})
        for name, ok in s.get("paper_checks", {}).items():
            rows.append((f"check {name}", f"not applicable: {why[name]}" if ok is None else "pass" if ok else "FAIL"))
    if "live" in s:
        lv = s["live"]
        rows.append(("live: real-time factor", f"{lv['achieved_real_time_factor'] or 0:.4f} (target "
                                               f"{lv['target_real_time_factor']:g}; first {lv['warm_up_steps']} "
                                               "step untimed)"))
        rows.append(("live: deadline misses", f"{lv['deadline_misses']} of {lv['points']} later than "
                                              f"{1e6 * lv['late_threshold_s']:.0f} us"))
        rows.append(("live: lateness", ", ".join(f"{name} {1e3 * lv[key]:.3f} ms" for name, key in (
            ("p50", "p50_lateness_s"), ("p99", "p99_lateness_s"), ("p99.9", "p999_lateness_s"),
            ("worst", "max_lateness_s")))))
        if lv.get("scheduling"):
            sched = lv["scheduling"]
            rows.append(("live: scheduling", f"{sched['policy']}, CPU {sched['cpu']}"
                         + (" (real-time given back)" if sched.get("given_back") else "")))
    for name, c in s.get("channels", {}).items():
        if c:
            rows.append((f"channel {name}", f"delay mean {c['mean_delay_s']:.3f} s, max {c['max_delay_s']:.3f} s; "
                         f"lost {c['loss_fraction']:.2%}, longest burst {c['longest_burst']:.0f}"))
    for name, d in s.get("device", {}).items():
        rows.append((f"device {name}", f"{d['received']:.0f} states, {d['late']:.0f} late steps, "
                     f"{sum(d['refused'].values()):.0f} datagrams refused, {d['saturated']:.0f} steps saturated, "
                     f"{d['outages']:.0f} outages ({d['outage_time']:.2f} s)"))
    return rows


def write_outputs(sc: Scenario, result: RunResult, out: Path, plots: bool = True) -> list[Path]:
    """results.csv, summary.json and (for a human-swarm scenario) the paper's figures."""
    out.mkdir(parents=True, exist_ok=True)
    write_csv(out / "results.csv", result.times, result.columns, result.values)
    write_json(out / "summary.json", result.summary)
    files = [out / "results.csv", out / "summary.json"]
    if plots and result.system and len(result.times) > 1:
        from hsi_cosim.paper.figures import paper_figures

        info = result.info
        partial = None
        if info.error:
            partial = f"{info.error.instance} failed at t = {info.error.time:.6g} s"
        elif info.interrupted:
            partial = f"interrupted by {info.interrupted} at t = {info.time:.6g} s"
        files += paper_figures(result.system, result.trajectory, result.signals, result.values, out, partial)
    return files


def reference(sc: Scenario, h: float, interruption: Interruption | None = None, progress: bool = False) -> RunResult:
    """The monolithic reference of a human-swarm scenario, with the same columns and summary as simulate()."""
    from hsi_cosim.paper.reference import available, simulate_reference

    system = PaperSystem.required(sc, "the reference")
    vecs = _vectors(sc)
    known = set(sc.record)
    record = list(sc.record) + [s for s in analysis.recorded(system, vecs) if s not in known]
    signals = available(system, record)
    info, times, values, minima = simulate_reference(system, sc.experiment, h, signals, sc.experiment.interval,
                                                     analysis.minimum_signals(system, vecs), interruption,
                                                     progress=progress)
    summary = _header(sc, info, "monolithic RK4")
    summary["communication_step_s"] = None
    summary["reference_step_s"] = h
    trajectory = _metrics(summary, sc, system, times, signals, values, minima)
    return RunResult(info, summary, times, signals, values, system, trajectory)
