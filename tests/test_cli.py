"""Bad input: one line naming the file, the path inside it and what was expected; exit 2; nothing written."""
import copy
import importlib
import json

import pytest

from helpers import PAPER, SCENARIOS
from hsi_cosim.cli import main

PAPER_RAW = json.loads(PAPER.read_text())


def mutate(change):
    raw = copy.deepcopy(PAPER_RAW)
    change(raw)
    return raw


def set_param(inst, name, value):
    return lambda raw: raw["instances"][inst]["parameters"].__setitem__(name, value)


CASES = [
    ("unknown top-level key", lambda r: r.__setitem__("colour", "red"), "'colour' was unexpected"),
    ("wrong type", lambda r: r["experiment"].__setitem__("step", "fast"), "experiment.step: 'fast' is not of type"),
    ("missing field", lambda r: r.pop("connections"), "'connections' is a required property"),
    ("unknown instance", lambda r: r["connections"].append(["ghost.y", "human.X_l"]),
     "connections.17: unknown instance 'ghost'"),
    ("unknown variable", lambda r: r["connections"].__setitem__(0, ["human.F", "master_arm.F_l"]),
     "connections.0: instance 'human' has no variable 'F'; did you mean F_l, F_ext?"),
    ("width mismatch", lambda r: r["connections"].__setitem__(6, ["master_arm.X_l", "delay_l2r.u[1:2]"]),
     "connections.6: master_arm.X_l has width 3 but delay_l2r.u[1:2] has width 2"),
    ("negative delay", set_param("delay_l2r", "T", -0.3),
     "instances.delay_l2r.parameters.T: T must be >= 0, got -0.3"),
    ("unknown parameter", set_param("swarm_ctrl", "gain", 1.0),
     "instances.swarm_ctrl.parameters.gain: instance 'swarm_ctrl' has no variable 'gain'"),
    ("wrong vector length", set_param("master_arm", "q_l_0", [0.1, 0.2]),
     "instances.master_arm.parameters.q_l_0: q_l_0 has 3 elements, got 2 values"),
    ("r_o >= R_o", set_param("swarm_ctrl", "r_o", [30, 5, 5]),
     "instances.swarm_ctrl.parameters.r_o: refused by the FMU: must be < R_o[1] = 22, got 30"),
    ("two tasks", set_param("swarm_ctrl", "tasks", "mean_x variance"),
     "instances.swarm_ctrl.parameters.tasks: refused by the FMU: must give m = 3 tasks"),
    ("step does not divide", lambda r: r["experiment"].__setitem__("step", 0.3),
     "experiment.step: stop_time - start_time = 140 s must be a whole number of steps"),
    ("not a structure key", lambda r: r["instances"]["swarm"].__setitem__("structure", {"legs": 4}),
     "instances.swarm.structure: SwarmPlant has no structural parameter 'legs'"),
    ("missing FMU file", lambda r: r["instances"]["human"].__setitem__("fmu", "nowhere/human.fmu"),
     "instances.human.fmu: expected a built-in FMU type"),
    ("input to input", lambda r: r["connections"].__setitem__(0, ["master_arm.F_l", "human.X_l"]),
     "connections.0: master_arm.F_l[1] is not an output"),
]


@pytest.mark.parametrize("label,change,message", CASES, ids=[c[0] for c in CASES])
def test_bad_scenarios_exit_2_with_one_line(tmp_path, fmu_dir, capsys, label, change, message):
    path = tmp_path / "bad.json"
    path.write_text(json.dumps(mutate(change)))
    out = tmp_path / "out"
    code = main(["--fmu-dir", str(fmu_dir), "run", str(path), "--out", str(out), "--quiet"])
    err = capsys.readouterr().err
    assert code == 2
    assert err.count("\n") == 1 and "Traceback" not in err
    assert err.startswith(f"hsi-cosim: error: {path}: ")
    assert message in err, err
    assert not out.exists()


def test_invalid_json_names_line_and_column(tmp_path, capsys):
    path = tmp_path / "broken.json"
    path.write_text('{"name": "x",\n "instances": }')
    assert main(["validate", str(path)]) == 2
    assert "broken.json: line 2 column" in capsys.readouterr().err


def test_validate_accepts_every_shipped_scenario(fmu_dir, capsys):
    for path in sorted(SCENARIOS.glob("*.json")):
        if json.loads(path.read_text()).get("instances"):
            assert main(["--fmu-dir", str(fmu_dir), "validate", str(path)]) == 0, path
    assert "valid" in capsys.readouterr().out


def test_info_lists_variables_units_and_feedthrough(fmu_dir, capsys):
    assert main(["--fmu-dir", str(fmu_dir), "info", "SwarmPlant"]) == 0
    out = capsys.readouterr().out
    assert "q_r" in out and "output" in out and "none" in out and " m " in out


def test_failed_run_exits_1_and_writes_partial_results(tmp_path, fmu_dir, capsys):
    raw = mutate(set_param("swarm_ctrl", "k_t", 50.0))  # far too stiff for 5 ms steps: diverges at once
    raw["experiment"]["stop_time"] = 1.0
    path = tmp_path / "stiff.json"
    path.write_text(json.dumps(raw))
    out = tmp_path / "out"
    assert main(["--fmu-dir", str(fmu_dir), "run", str(path), "--out", str(out), "--quiet"]) == 1
    err = capsys.readouterr().err
    assert err.count("\n") == 1 and "instance 'swarm_ctrl' failed at t = 0.05 s" in err and "non-finite" in err
    summary = json.loads((out / "summary.json").read_text())
    assert summary["partial"] is True and "non-finite" in summary["error"] and "paper_checks" not in summary
    assert summary["time_reached"] == pytest.approx(0.045)
    assert (out / "fig3_task_functions.png").stat().st_size > 5000  # the figures of a partial run are drawn


@pytest.mark.parametrize("version, library", [(2, "pythonfmu"), (3, "pythonfmu3")])
def test_a_build_on_another_pythonfmu_release_is_refused_in_one_line(tmp_path, capsys, monkeypatch, version, library):
    """The FMUs rely on the internals of one release of each library (docs/fmus.md): another one installed
    stops the build with exit 2, one line saying which to install, and nothing written."""
    monkeypatch.setattr(importlib.import_module(library), "__version__", "9.9.9")
    out = tmp_path / "fmus"
    assert main(["build", "--out", str(out), "--fmi-version", str(version)]) == 2
    err = capsys.readouterr().err.strip()
    assert len(err.splitlines()) == 1 and f"{library} 9.9.9 is installed" in err, err
    assert f"pip install {library}==" in err
    assert not out.exists() or not any(out.iterdir())
