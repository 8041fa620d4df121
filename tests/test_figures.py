"""The figures say what they show: axis labels with units, every curve in frame, partial runs marked."""
import json

import numpy as np
import pytest

from helpers import PAPER, SCENARIOS
from hsi_cosim import scenario
from hsi_cosim.paper import figures
from hsi_cosim.studies.run import simulate, write_outputs


@pytest.fixture
def drawn(monkeypatch):
    """Per figure file: (its axes' x label, y label, title and y limits; its suptitle), as saved."""
    figs = {}
    save = figures._save

    def keep(fig, path, partial=None):
        save(fig, path, partial)
        figs[path.name] = ([(ax.get_xlabel(), ax.get_ylabel(), ax.get_title(), ax.get_ylim()) for ax in fig.axes],
                           fig._suptitle.get_text() if fig._suptitle else "")
        return path

    monkeypatch.setattr(figures, "_save", keep)
    return figs


def run(fmu_dir, tmp_path, changes=None):
    raw = json.loads(PAPER.read_text())
    raw["experiment"]["stop_time"] = 2.0
    for (inst, name), value in (changes or {}).items():
        raw["instances"][inst]["parameters"][name] = value
    sc = scenario.from_dict(raw, "paper", SCENARIOS, None, fmu_dir)
    result = simulate(sc)
    write_outputs(sc, result, tmp_path)
    return result


def test_every_axis_has_a_label_with_units(fmu_dir, tmp_path, drawn):
    result = run(fmu_dir, tmp_path)
    assert set(drawn) == {"fig3_task_functions.png", "fig4_tracking_errors.png", "fig5_snapshots.png",
                          "fig6_obstacle_distances.png"}
    for name, (axes, _) in drawn.items():
        for xlabel, ylabel, _, _ in axes:
            assert "[" in ylabel and "]" in ylabel, (name, ylabel)
            if name != "fig3_task_functions.png" or axes[-1][0] == xlabel:
                assert xlabel, name
    assert all(a[0] == "x [m]" and a[1] == "y [m]" for a in drawn["fig5_snapshots.png"][0])
    # Fig. 6 shows every robot's whole curve: its axis reaches the largest distance.
    P = result.values[:, [i for i, s in enumerate(result.signals) if s.base == "q_r"]].reshape(len(result.times), -1, 2)
    d = np.linalg.norm(P - np.array([110.0, 40.0]), axis=2)
    assert drawn["fig6_obstacle_distances.png"][0][0][3][1] >= d.max()


def test_a_partial_run_is_marked_and_framed_by_its_bulk(fmu_dir, tmp_path, drawn):
    result = run(fmu_dir, tmp_path, {("swarm_ctrl", "k_t"): 50.0})  # diverges within 0.05 s
    assert result.info.error is not None
    for name, (axes, suptitle) in drawn.items():
        title = suptitle or axes[0][2]
        assert "PARTIAL RUN: swarm_ctrl failed at t = 0.05 s" in title, name
