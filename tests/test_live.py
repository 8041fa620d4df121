"""hsi-cosim live: a run paced to the wall clock, its deadline statistics, and a machine that cannot keep up."""
import json

import numpy as np
import pytest

from conftest import SCENARIOS
from hsi_cosim import scenario
from hsi_cosim.cli import main
from hsi_cosim.engine.pacing import Pacer
from hsi_cosim.studies.run import simulate


@pytest.mark.parametrize("rtf, stop", [(1.0, 5.0), (4.0, 8.0)])
def test_a_paced_run_follows_the_wall_clock_within_2_percent(fmu_dir, rtf, stop):
    sc = scenario.load(SCENARIOS / "paper.json", {"experiment.stop_time": stop}, fmu_dir)
    pacer = Pacer(rtf)
    result = simulate(sc, extra_observers=[pacer])
    live = pacer.summary()
    assert not result.info.partial and live["points"] == round(stop / sc.experiment.step)
    assert abs(live["paced_wall_time_s"] - stop / rtf) < 0.02 * stop / rtf
    assert abs(live["achieved_real_time_factor"] - rtf) < 0.02 * rtf
    # this machine keeps up: 99 % of the points on time or nearly, a hiccup of the machine at worst
    assert live["p99_lateness_s"] < sc.experiment.step / rtf and live["deadline_misses"] < 0.05 * live["points"]


def test_hsi_cosim_live_writes_results_marked_live(fmu_dir, tmp_path, capsys):
    out = tmp_path / "live"
    assert main(["--fmu-dir", str(fmu_dir), "live", str(SCENARIOS / "paper.json"), "--stop-time", "1", "--rtf", "2",
                 "--out", str(out), "--no-plots"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["live"]["live"] and summary["live"]["target_real_time_factor"] == 2.0
    assert (out / "results.csv").read_text().count("\n") == 1 + 21  # every 50 ms of 1 s
    printed = capsys.readouterr()
    assert "live: deadline misses" in printed.out and "real-time factor" in printed.err  # the live status line


def test_a_machine_that_cannot_keep_up_is_told_at_once_and_stops_if_asked(fmu_dir, tmp_path, capsys):
    out = tmp_path / "late"
    code = main(["--fmu-dir", str(fmu_dir), "live", str(SCENARIOS / "paper.json"), "--stop-time", "10", "--rtf",
                 "1000", "--stop-if-late", "--out", str(out), "--quiet", "--no-plots"])
    assert code == 1
    err = capsys.readouterr().err
    assert "instance 'live pacing' failed at t =" in err and "cannot keep up at real-time factor 1000" in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["partial"] and summary["live"]["fell_behind"] and summary["time_reached"] < 10.0


def test_the_live_view_draws_off_screen_without_slowing_the_loop(fmu_dir, tmp_path):
    """--view-snapshot: the drawing process (matplotlib, Agg) writes its last frame; the pacing stays on time."""
    out, png = tmp_path / "view", tmp_path / "view.png"
    assert main(["--fmu-dir", str(fmu_dir), "live", str(SCENARIOS / "paper.json"), "--stop-time", "3",
                 "--view-snapshot", str(png), "--out", str(out), "--quiet", "--no-plots"]) == 0
    live = json.loads((out / "summary.json").read_text())["live"]
    assert abs(live["paced_wall_time_s"] - 3.0) < 0.02 * 3.0 and live["p99_lateness_s"] < 0.005
    from matplotlib.image import imread

    image = imread(png)
    assert image.shape[0] > 300 and image.shape[1] > 800
    assert image[..., :3].std() > 0.05  # drawn: robots, obstacles and curves, not a blank canvas


def test_the_operator_recorded_live_replays_the_live_run(fmu_dir, tmp_path):
    """operator.csv (the human's F_l at every step) through examples/hsi_force_playback.py reproduces the live run."""
    from fmu_build import build_script

    out = tmp_path / "live"
    assert main(["--fmu-dir", str(fmu_dir), "live", str(SCENARIOS / "paper.json"), "--stop-time", "30", "--rtf", "10",
                 "--out", str(out), "--quiet", "--no-plots"]) == 0
    summary = json.loads((out / "summary.json").read_text())
    assert summary["live"]["operator_record"] == "operator.csv"
    root = SCENARIOS.parent
    playback = build_script(root / "examples" / "hsi_force_playback.py", fmu_dir)
    raw = json.loads((root / "examples" / "recorded_human.json").read_text())
    raw["instances"]["human"] = {"fmu": str(playback), "parameters": {"table": str(out / "operator.csv")}}
    raw["experiment"].update(stop_time=30.0)
    replay = simulate(scenario.from_dict(raw, "recorded_human", root / "examples", None, fmu_dir))
    live = np.genfromtxt(out / "results.csv", delimiter=",", names=True, deletechars="")
    for c in [f"master_arm.X_l[{i}]" for i in (1, 2, 3)] + [f"swarm_ctrl.X_r[{i}]" for i in (1, 2, 3)]:
        assert np.max(np.abs(replay.values[:, replay.columns.index(c)] - live[c])) < 1e-6, c  # CSV: 12 digits
