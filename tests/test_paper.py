"""The whole loop against the paper's claims (Sec. V), from summary.json of `hsi-cosim run`."""
import json

import numpy as np
import pytest
from fmpy.util import read_csv

from helpers import SCENARIOS
from hsi_cosim.cli import main


@pytest.fixture(scope="module")
def paper_run(tmp_path_factory, fmu_dir):
    out = tmp_path_factory.mktemp("paper")
    assert main(["--fmu-dir", str(fmu_dir), "run", str(SCENARIOS / "paper.json"), "--out", str(out), "--quiet"]) == 0
    return out, json.loads((out / "summary.json").read_text())


def test_tracking_errors_meet_the_paper(paper_run):
    _, s = paper_run
    assert set(s["tracking_error_at"]) == {"50", "80", "100", "140"}  # each human segment's end
    for t_end, err in s["tracking_error_at"].items():
        assert max(abs(e) for e in err) < 0.2, (t_end, err)
    assert len(s["tracking_error_final"]) == 3 and max(abs(e) for e in s["tracking_error_final"]) < 0.05


def test_obstacles_and_collisions_meet_the_paper(paper_run):
    _, s = paper_run
    for o in s["min_obstacle_distance"]:
        assert o["min_distance"] > o["r_o"], o  # no robot ever within r_o
    largest = max(s["min_obstacle_distance"], key=lambda o: o["R_o"])
    assert largest["R_o"] == 22 and largest["r_o"] == 16
    assert largest["min_distance"] < largest["R_o"]  # at least one robot enters the R_o band
    assert s["min_inter_robot_distance"] > s["collision_radius"] == 3.0


def test_summary_and_files(paper_run):
    out, s = paper_run
    assert s["steps"] == 140000 and s["communication_step_s"] == 0.001 and not s["partial"]  # the haptic rate
    assert s["wall_time_s"] > 0 and s["real_time_factor"] == pytest.approx(140 / s["wall_time_s"])
    assert all(s["paper_checks"].values())
    for name in ("fig3_task_functions", "fig4_tracking_errors", "fig5_snapshots", "fig6_obstacle_distances"):
        assert (out / f"{name}.png").stat().st_size > 10_000
    traj = read_csv(out / "results.csv")
    assert len(traj) == 2801 and "master_arm.X_l[1]" in traj.dtype.names and "swarm.q_r[16]" in traj.dtype.names
    # Before 20 s there is no human force (free motion); afterwards there is.
    F = np.column_stack([traj[f"human.F_l[{i}]"] for i in (1, 2, 3)])
    assert np.all(F[traj["time"] < 20.0] == 0.0) and np.any(F[traj["time"] > 20.0] != 0.0)


@pytest.mark.parametrize("name", ["no_delay", "large_swarm"])
def test_other_scenarios_run(tmp_path, fmu_dir, name):
    out = tmp_path / name
    assert main(["--fmu-dir", str(fmu_dir), "run", str(SCENARIOS / f"{name}.json"), "--out", str(out),
                 "--stop-time", "25", "--quiet"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert not s["partial"] and s["min_inter_robot_distance"] > s["collision_radius"]
    assert all(o["min_distance"] > o["r_o"] for o in s["min_obstacle_distance"])


def test_the_multirate_paper_run_agrees_with_the_single_rate_run(fmu_dir):
    """paper_multirate.json (haptic side at 1 ms, swarm side and channels at 5 ms) against paper.json at 1 ms."""
    from hsi_cosim import scenario
    from hsi_cosim.studies.run import simulate

    stop = {"experiment.stop_time": 30.0}
    sc = scenario.load(SCENARIOS / "paper_multirate.json", stop, fmu_dir)
    assert [s.multiple for s in sc.instances] == [1, 1, 1, 5, 5, 5, 5]
    multi = simulate(sc)
    single = simulate(scenario.load(SCENARIOS / "paper.json", stop, fmu_dir))  # 1 ms
    assert np.array_equal(multi.times, single.times)
    for k, sig in enumerate(single.signals):
        if sig.base in ("X_l", "X_r"):
            a, b = multi.values[:, multi.signals.index(sig)], single.values[:, k]
            assert np.max(np.abs(a - b)) < 0.005 * np.ptp(b), sig  # within 0.5 % of the signal's range



def test_a_check_a_scenario_declares_not_applicable_is_reported_so(tmp_path, fmu_dir, capsys):
    """Not judged (None in summary.json), its reason in the summary and the table; the others as before."""
    from hsi_cosim.paper import analysis
    from hsi_cosim.scenario.loader import _SCHEMA as SCHEMA

    names = SCHEMA["properties"]["checks_not_applicable"]["propertyNames"]["enum"]
    assert sorted(names) == sorted(analysis.paper_checks({}))  # the schema names every check there is
    raw = json.loads((SCENARIOS / "paper_5ms.json").read_text())  # the same checks, a shorter run
    raw["checks_not_applicable"] = {"no_collision": "a test of the report"}
    path = tmp_path / "paper_na.json"
    path.write_text(json.dumps(raw))
    out = tmp_path / "out"
    assert main(["--fmu-dir", str(fmu_dir), "run", str(path), "--out", str(out), "--no-plots"]) == 0
    s = json.loads((out / "summary.json").read_text())
    assert s["paper_checks"]["no_collision"] is None and s["paper_checks_not_applicable"] == raw[
        "checks_not_applicable"]
    assert all(ok for name, ok in s["paper_checks"].items() if name != "no_collision")
    assert "check no_collision" in (text := capsys.readouterr().out) and "not applicable: a test of the report" in text
