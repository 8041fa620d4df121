"""Monolithic reference, convergence, the storage functional (14)/(19), and Dask sweeps."""
import csv
import json
from types import SimpleNamespace

import numpy as np
import pytest

from helpers import PAPER, SCENARIOS
from hsi_cosim import scenario
from hsi_cosim.cli import main
from hsi_cosim.engine.signals import Signal
from hsi_cosim.paper import analysis
from hsi_cosim.paper.reference import History
from hsi_cosim.paper.storage import WindowIntegral
from hsi_cosim.studies import convergence
from hsi_cosim.studies.run import reference, simulate

TRUE_THETA = {"master_ctrl": {"Theta_hat_l_0": [0.7, 421.675, 93.85, 187.5, 422.275, 93.85, 0.0, 0.0]},
              "swarm_ctrl": {"Theta_hat_r_0": [2.0] * 16 + [1.0] * 16}}


def paper(fmu_dir, name="paper_5ms.json", changes=None, **experiment):
    raw = json.loads((SCENARIOS / name).read_text())
    raw["experiment"].update(experiment)
    for inst, params in (changes or {}).items():
        raw["instances"][inst]["parameters"].update(params)
    return scenario.from_dict(raw, str(SCENARIOS / name), SCENARIOS, None, fmu_dir)


def test_history_hermite_interpolation_is_exact_for_cubics():
    f = lambda t: np.array([t**3 - 2 * t, 1.0, t * t])  # noqa: E731
    df = lambda t: np.array([3 * t * t - 2, 0.0, 2 * t])  # noqa: E731
    h = History(0.0, f(0.0), df(0.0))
    for k in range(1, 5):
        h.append(0.1 * k, f(0.1 * k), df(0.1 * k))
    X, dX = h.at(0.237, 0.1)
    assert np.allclose(X, f(0.237), atol=1e-12)
    assert np.allclose(h.at(-1.0, 0.1)[0], f(0.0))  # constant history before t0


def test_common_interval_is_the_smallest_multiple_every_step_divides():
    assert convergence.common_interval([0.02, 0.01, 0.005, 0.002, 0.001], 0.05) == pytest.approx(0.1, abs=1e-15)
    assert convergence.common_interval([0.003], 0.05) == pytest.approx(0.15, abs=1e-15)  # 50 steps of 3 ms
    assert convergence.common_interval([0.01, 0.004], 0.02) == pytest.approx(0.02, abs=1e-15)
    assert convergence.common_interval([0.0075], 0.01) == pytest.approx(0.03, abs=1e-15)


def test_window_integral_known_answers():
    """int_{t-T}^t g for g(t) = 2 + t sampled every 0.1 s (trapezoid: exact for a line), g = g(0) before t = 0."""
    w = WindowIntegral(0.5)
    got = {round(0.1 * k, 9): w.add(0.1 * k, 2.0 + 0.1 * k) for k in range(11)}
    assert got[0.0] == pytest.approx(2.0 * 0.5)               # all of the window before the start
    assert got[0.3] == pytest.approx(2.0 * 0.2 + 0.6 + 0.045)  # 0.2 s of history, then int_0^0.3 (2 + t)
    assert got[1.0] == pytest.approx(1.0 + (1.0 - 0.25) / 2)  # int_0.5^1 (2 + t)
    w2 = WindowIntegral(0.25)  # a window edge between two samples: linear interpolation of the cumulative sum
    got2 = [w2.add(0.1 * k, 1.0) for k in range(6)]
    assert got2[-1] == pytest.approx(0.25)


def test_summary_metrics_known_answers():
    system = SimpleNamespace(roles={"master_arm": "arm", "swarm_controller": "ctrl", "swarm": "plant"}, alpha=10.0,
                             dims=2,
                             segments=[(20.0, None), (50.0, None), (55.0, None)], R_o=np.array([22.0, 8.0]),
                             r_o=np.array([16.0, 5.0]), centres=np.array([[110.0, 40.0], [75.0, -2.0]]), r_c=3.0)
    times = np.arange(0.0, 61.0, 10.0)
    signals = [Signal("arm", f"X_l[{i}]") for i in (1, 2, 3)] + [Signal("ctrl", f"X_r[{i}]") for i in (1, 2, 3)]
    k = np.arange(len(times))[:, None]
    X_l = np.hstack([0.1 * k, 0.2 * k, np.ones_like(k)])
    err = np.hstack([k, -k, 0.5 * k])
    values = np.hstack([X_l, 10.0 * X_l - err])
    trajectory = analysis.Trajectory.of(system, times, signals, values)
    out = analysis.summary_metrics(system, trajectory, np.array([20.5, 9.0, 4.25]), 60.0)
    assert out["tracking_error_final"] == pytest.approx([6, -6, 3]) and out["tracking_error_final_time"] == 60.0
    assert list(out["tracking_error_at"]) == ["50", "60"]  # 55 s is not a recorded time
    assert out["tracking_error_at"]["50"] == pytest.approx([5, -5, 2.5])
    assert [o["min_distance"] for o in out["min_obstacle_distance"]] == [20.5, 9.0]
    assert out["min_obstacle_distance"][0] == {"centre": [110.0, 40.0], "R_o": 22.0, "r_o": 16.0, "min_distance": 20.5}
    assert out["min_inter_robot_distance"] == 4.25 and out["collision_radius"] == 3.0
    checks = analysis.paper_checks(out)
    assert checks == {"tracking_below_0.2_at_segment_ends": False, "tracking_below_0.05_at_stop": False,
                      "no_robot_within_r_o": True, "a_robot_entered_largest_R_o": True, "no_collision": True}


def test_off_grid_stop_keeps_the_storage_columns(fmu_dir, tmp_path):
    """One sampling rule: a stop time off the output grid keeps its last point in every recorded series."""
    out = tmp_path / "run"
    assert main(["--fmu-dir", str(fmu_dir), "run", str(PAPER), "--stop-time", "1.02", "--step",
                 "0.01", "--storage", "--out", str(out), "--quiet"]) == 0
    lines = (out / "results.csv").read_text().splitlines()
    assert lines[0].endswith('"storage.V","storage.W","storage.E"')
    assert [float(x.split(",")[0]) for x in lines[-2:]] == [1.0, 1.02]  # the grid, then the stop time
    assert (out / "fig_storage.png").stat().st_size > 5000


@pytest.mark.parametrize("name", ["paper_5ms.json", "no_delay.json"])
def test_reference_agrees_with_the_cosimulation(fmu_dir, name):
    sc = paper(fmu_dir, name, stop_time=2.0, step=0.002, output_interval=0.01)
    ref, run = reference(sc, 0.001), simulate(sc)
    assert ref.info.error is None and ref.signals == [s for s in ref.signals if s in run.signals]
    cols = [s for s in ref.signals if s.base in ("X_l", "X_r")]
    d = convergence.differences(run, ref, cols)
    assert d.shape == (201, 6)
    assert np.max(np.abs(d)) < 0.02  # vs signals of size 1..50


def test_error_shrinks_at_the_couplings_order(fmu_dir):
    """The zero-order hold makes the co-simulation first order in the step; linear extrapolation into the
    FMUs that take input derivatives (and u_k into the delay lines) makes it second order, across the
    operator's first switch at 20 s too (the human gives dF_l/dt, the reference's stages keep the step's
    target)."""
    orders = {"hold": (0.8, 1.3), "linear": (1.8, 2.3)}
    rows, _ = convergence.study(lambda h, c: paper(fmu_dir, stop_time=21.0, step=h, output_interval=0.02,
                                                   coupling=c), [0.02, 0.01, 0.005], 0.0025, couplings=list(orders))
    by_signal: dict[tuple[str, str], list] = {}
    for r in rows:
        by_signal.setdefault((r.coupling, r.signal), []).append(r)
    assert len(by_signal) == 12
    for (coupling, signal), rs in by_signal.items():
        errors = [r.rms for r in sorted(rs, key=lambda r: -r.step)]
        assert errors[0] > errors[1] > errors[2], signal
        measured = [r.order for r in rs if r.order is not None]
        low, high = orders[coupling]
        assert all(low < o < high for o in measured), (coupling, signal, measured)


def test_storage_function_is_non_increasing_in_free_motion(fmu_dir):
    """Theorem 3.1: F_l = F_r = 0 (free motion before 20 s) gives dV/dt <= 0."""
    sc = paper(fmu_dir, changes=TRUE_THETA, stop_time=20.0, step=0.01)
    r = simulate(sc, storage=True)
    st = r.summary["storage"]
    V = r.values[:, r.signals.index(Signal("storage", "V"))]
    assert V[0] > 5 * V[-1] > 0  # V decays from the initial mismatch
    assert st["max_rise_V"] <= 1e-9 * st["V_initial"]


def test_storage_with_the_passive_human_follows_eq19(fmu_dir):
    """Corollary 3.2: with the human spring-damper, W = V - alpha int F_l^T p_l is non-increasing."""
    sc = paper(fmu_dir, changes=TRUE_THETA, stop_time=30.0, step=0.01)
    r = simulate(sc, storage=True)
    st = r.summary["storage"]
    assert st["max_rise_V"] > 0.01  # the human supplies energy after 20 s ...
    # ... and W accounts for it: what is left is the O(h^2) quadrature error of the supplied energy.
    assert st["max_rise_W"] <= 0.01 * st["max_rise_V"]


def test_sweep_on_a_local_cluster(tmp_path, fmu_dir):
    sweep = tmp_path / "small.json"
    sweep.write_text(json.dumps({
        "name": "small", "base": str(PAPER), "set": {"experiment.stop_time": 1.0},
        "grid": {"delay_l2r.T": [0.1, 0.3], "delay_r2l.T": [0.2, -1.0]}}))
    out = tmp_path / "out"
    code = main(["--fmu-dir", str(fmu_dir), "sweep", str(sweep), "--workers", "2", "--out", str(out), "--quiet"])
    assert code == 2  # T = -1 is bad input, found before anything runs
    sweep.write_text(sweep.read_text().replace("-1.0", "0.5"))
    assert main(["--fmu-dir", str(fmu_dir), "sweep", str(sweep), "--workers", "2", "--out", str(out),
                 "--quiet"]) == 0
    rows = list(csv.DictReader(open(out / "sweep.csv")))
    assert [(r["delay_l2r.T"], r["delay_r2l.T"]) for r in rows] == [("0.1", "0.2"), ("0.1", "0.5"),
                                                                   ("0.3", "0.2"), ("0.3", "0.5")]
    assert all(r["error"] == "" and float(r["time_reached"]) == 1.0 for r in rows)
    assert len({r["final_tracking_error"] for r in rows}) == 4  # the delays change the runs
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["workers"] == 2 and meta["cases"] == 4
    assert (out / "heatmap_final_tracking_error.png").stat().st_size > 5000


def test_a_sweep_case_and_a_run_option_override_alike(tmp_path, fmu_dir):
    """experiment.step in a sweep case is applied as --step is: the output interval follows the step."""
    from hsi_cosim.studies.sweep_spec import load_cases, prepare

    sweep = tmp_path / "steps.json"
    sweep.write_text(json.dumps({"name": "steps", "base": str(PAPER),
                                 "cases": [{"experiment.step": 0.004}, {"experiment.step": 0.002}]}))
    spec, base, cases = load_cases(sweep)
    prepared, _ = prepare(base, cases, str(fmu_dir))
    from_sweep = [raw["experiment"]["output_interval"] for raw in prepared]  # validated by prepare()
    from_cli = [scenario.load(PAPER, {"experiment.step": h}, fmu_dir).experiment.interval
                for h in (0.004, 0.002)]
    assert from_sweep == from_cli == [pytest.approx(0.048), pytest.approx(0.05)]


def test_reference_and_storage_from_the_command_line(fmu_dir, tmp_path):
    out = tmp_path / "ref"
    assert main(["--fmu-dir", str(fmu_dir), "reference", str(PAPER), "--stop-time", "0.5",
                 "--out", str(out), "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["algorithm"] == "monolithic RK4" and s["steps"] == 500 and (out / "fig3_task_functions.png").exists()
    run = tmp_path / "run"
    assert main(["--fmu-dir", str(fmu_dir), "run", str(PAPER), "--stop-time", "1", "--storage",
                 "--out", str(run), "--quiet"]) == 0
    assert (run / "fig_storage.png").stat().st_size > 5000
    assert "storage.V" in (run / "results.csv").read_text().splitlines()[0]


def test_convergence_of_a_multirate_scenario_varies_the_base_step(fmu_dir, tmp_path, capsys):
    """The step multiples stay: at base step h the swarm side steps by 5 h."""
    out = tmp_path / "conv"
    assert main(["--fmu-dir", str(fmu_dir), "convergence", str(SCENARIOS / "paper_multirate.json"), "--steps",
                 "0.002,0.001", "--stop-time", "0.5", "--out", str(out)]) == 0
    rows = list(csv.DictReader(open(out / "convergence.csv")))
    assert sorted({r["step_s"] for r in rows}) == ["0.001", "0.002"] and len(rows) == 12
    assert all(float(r["relative_max"]) < 0.05 for r in rows)


def test_a_non_passive_operator_breaks_condition_18_but_not_the_energy_balance(fmu_dir):
    """Negative damping B_neg = 2 (net -1 N.s/m): the supplied energy E and V grow above V(0); W still does not rise."""
    runs = {}
    for B_neg in (0.0, 2.0):
        sc = paper(fmu_dir, "nonpassive_operator.json", {"human": {"B_neg": B_neg}}, stop_time=60.0)
        runs[B_neg] = simulate(sc, storage=True).summary["storage"]
    passive, active = runs[0.0], runs[2.0]
    assert passive["V_max"] <= passive["V_initial"] * (1 + 1e-9)  # the passive operator never lifts V above V(0)
    assert active["V_max"] > 1.2 * active["V_initial"]  # energy injected: V(t) > V(0)
    assert active["E_final"] > 1.5 * passive["E_final"]
    for st in runs.values():
        assert st["max_rise_W"] < 0.01  # (19) holds whatever the human does: W rises only by quadrature error


def test_the_measured_order_fits_the_bounded_steps_only():
    """Errors 1e-4 h^2 at 2.5, 5 and 10 ms and a diverged run at 20 ms: order 2 from the three, not the four."""
    Row = convergence.Row
    rows = [Row("linear", h, "x", 1e-4 * (h / 0.0025) ** 2, 2e-4 * (h / 0.0025) ** 2, 1.0, None, 0.0)
            for h in (0.0025, 0.005, 0.01)] + [Row("linear", 0.02, "x", 1e30, 1e31, 1.0, None, 0.0)]
    assert convergence.measured_order(rows, "linear") == pytest.approx(2.0, abs=1e-9)
    assert convergence.measured_order(rows[-1:], "linear") is None


def test_a_run_that_diverges_is_reported_as_diverged_not_compared_over_its_start(fmu_dir):
    """Quadratic extrapolation at 50 ms fails within 2 s (non-finite outputs): its rows are inf, and the
    bounded 10 ms run alone gives no fitted order."""
    rows, _ = convergence.study(lambda h, c: paper(fmu_dir, stop_time=3.0, step=h, output_interval=0.05, coupling=c),
                                [0.05, 0.01], 0.01, couplings=["quadratic"])
    assert all(r.rms == r.max == float("inf") for r in rows if r.step == 0.05)
    assert all(np.isfinite(r.rms) and r.relative_max < 0.1 for r in rows if r.step == 0.01)
    assert convergence.measured_order(rows, "quadratic") is None
    assert convergence.largest_accurate_step(rows, "quadratic") == 0.01
