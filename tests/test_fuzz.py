"""Property-based tests of the loader and the CLI: any input ends in a clear answer, never a traceback.

For any JSON document, and for random mutations of paper.json, `validate` and
`run --stop-time 0.01` exit 0 (valid), 2 (bad input, one line) or, for a valid
scenario whose run fails at once (say a gain of 1e300), 1 with the failing
instance named; nothing is written outside --out. The same for any value of the
options of run, live, linearize, convergence and reference, and for sweep files
near the sweep schema: answered within a bound, nothing written on exit 2.
"""
import copy
import json
import time
from pathlib import Path

from hypothesis import HealthCheck, event, given, settings
from hypothesis import strategies as st

from helpers import PAPER
from hsi_cosim.cli import main

PAPER_RAW = json.loads(PAPER.read_text())
SETTINGS = settings(max_examples=100, deadline=None, derandomize=True,
                    suppress_health_check=[HealthCheck.function_scoped_fixture, HealthCheck.too_slow])

scalars = st.none() | st.booleans() | st.integers(-10**6, 10**6) | st.floats(allow_nan=False, allow_infinity=False) \
    | st.text(max_size=12)
documents = st.recursive(scalars, lambda inner: st.lists(inner, max_size=4)
                         | st.dictionaries(st.text(max_size=10), inner, max_size=4), max_leaves=12)


def paths(doc, prefix=()):
    """Every path (tuple of keys and indices) into a document."""
    yield prefix
    if isinstance(doc, dict):
        for k, v in doc.items():
            yield from paths(v, (*prefix, k))
    elif isinstance(doc, list):
        for i, v in enumerate(doc):
            yield from paths(v, (*prefix, i))


ALL_PATHS = [p for p in paths(PAPER_RAW) if p and p[0] != "choices"]


@st.composite
def mutations(draw):
    """paper.json with one to three values replaced by any JSON value, or deleted."""
    doc = copy.deepcopy(PAPER_RAW)
    for _ in range(draw(st.integers(1, 3))):
        path = draw(st.sampled_from(ALL_PATHS))
        parent = doc
        try:
            for key in path[:-1]:
                parent = parent[key]
            if draw(st.booleans()) and isinstance(parent, dict):
                parent.pop(path[-1], None)
            else:
                parent[path[-1]] = draw(documents)
        except (KeyError, IndexError, TypeError):  # an earlier mutation removed the way there
            continue
    return doc


def answer(tmp_path, capsys, argv):
    capsys.readouterr()
    code = main(argv)
    err = capsys.readouterr().err
    assert "Traceback" not in err
    if code == 2:
        assert err.count("\n") == 1 and err.startswith("hsi-cosim: error: "), err
    elif code == 1:
        assert "failed at t = " in err and "instance '" in err, err
    else:
        assert code == 0, (code, err)
    return code


@SETTINGS
@given(doc=documents)
def test_any_json_document_is_answered(tmp_path, capsys, fmu_dir, doc):
    path = tmp_path / "any.json"
    path.write_text(json.dumps(doc))
    assert answer(tmp_path, capsys, ["--fmu-dir", str(fmu_dir), "validate", str(path)]) == 2


def written(tmp_path_factory, monkeypatch, name: str, doc: object) -> Path:
    """``doc`` as the JSON file ``name`` in a fresh folder, the working directory from now on."""
    work = tmp_path_factory.mktemp(name.split(".")[0])
    monkeypatch.chdir(work)
    (work / name).write_text(json.dumps(doc))
    return work / name


@SETTINGS
@given(doc=mutations())
def test_mutations_of_the_paper_scenario_are_answered(tmp_path_factory, capsys, fmu_dir, monkeypatch, doc):
    path = written(tmp_path_factory, monkeypatch, "mutant.json", doc)
    work, out = path.parent, path.parent / "out"
    base = ["--fmu-dir", str(fmu_dir)]
    answer(work, capsys, [*base, "validate", str(path)])
    code = answer(work, capsys, [*base, "run", str(path), "--stop-time", "0.01", "--out", str(out), "--quiet",
                                 "--no-plots"])
    assert sorted(p.name for p in work.iterdir()) == (["mutant.json", "out"] if code != 2 else ["mutant.json"])


# Option values: what a user could type, bad or good. Good values keep a run short (the contract is about
# answers, not long runs); bad ones include NaN, infinities, huge and negative numbers, text and unicode.
odd = st.sampled_from(["nan", "NaN", "inf", "-inf", "1e400", "-1", "0", "-0", "1e308", "1e-300", "1e12", "abc",
                       "", " ", "１", "٣", "1,2", "0x10", "--", "1e", "∞"]) | st.text(max_size=6) \
    | st.floats().map(repr) | st.integers(-10**20, 10**20).map(str)
OPTIONS = {  # command -> option -> good values (the odd ones are added to each)
    "run": {"--step": ["0.005", "0.01"], "--stop-time": ["0.01", "0.02"], "--algorithm": ["jacobi"],
            "--fmi-version": ["2", "3"]},
    "live": {"--rtf": ["50", "1000"], "--stop-time": ["0.01"]},
    "linearize": {"--pade": ["1", "2"], "--delays": ["0.3", "0.1,0.2"], "--step": ["0.01"],
                  "--stop-time": ["0.02"]},
    "convergence": {"--steps": ["0.01,0.005"], "--reference-step": ["0.005"], "--stop-time": ["0.02"]},
    "reference": {"--step": ["0.01"], "--stop-time": ["0.02"]},
}
ALWAYS = {"run": ["--stop-time", "0.01", "--quiet", "--no-plots"], "live": ["--stop-time", "0.01", "--quiet",
          "--no-plots", "--rtf", "1000"], "linearize": ["--stop-time", "0.02", "--pade", "1", "--delays", "0.3"],
          "convergence": ["--stop-time", "0.02", "--steps", "0.01,0.005"],
          "reference": ["--stop-time", "0.02", "--quiet", "--no-plots"]}


@st.composite
def command_lines(draw):
    """A command with one to three of its options set to any value (after short defaults, which they override)."""
    command = draw(st.sampled_from(sorted(OPTIONS)))
    options = draw(st.lists(st.sampled_from(sorted(OPTIONS[command])), min_size=1, max_size=3, unique=True))
    argv = list(ALWAYS[command])
    for option in options:
        argv += [option, draw(st.sampled_from(OPTIONS[command][option]) | odd)]
    return command, argv


def check_contract(capsys, work: Path, argv: list[str], inputs: set[str], bound_s: float = 60.0) -> int:
    """Exit 0, 1 or 2 as the README says, within ``bound_s``; on exit 2 nothing but the inputs in ``work``."""
    t0 = time.monotonic()
    code = answer(work, capsys, argv)
    assert time.monotonic() - t0 < bound_s, f"{argv} took {time.monotonic() - t0:.0f} s"
    if code == 2:
        assert {p.name for p in work.iterdir()} == inputs, argv
    event(f"exit {code}")
    return code


@settings(SETTINGS, max_examples=40)
@given(line=command_lines())
def test_any_option_value_is_answered(tmp_path_factory, capsys, fmu_dir, monkeypatch, line):
    command, options = line
    work = tmp_path_factory.mktemp("options")
    monkeypatch.chdir(work)
    argv = ["--fmu-dir", str(fmu_dir), command, str(PAPER), *options, "--out", str(work / "out")]
    check_contract(capsys, work, argv, set())


SWEEP_KEYS = ["delay_l2r.T", "delay_r2l.T", "human.K", "swarm_ctrl.k_t", "experiment.step", "master_arm.l1",
              "swarm_ctrl.structure.robots", "nowhere.x", "delay_l2r.T+delay_r2l.T", ""]
delays = st.sampled_from([0.1, 0.2, 0.3])
values = st.none() | st.booleans() | st.floats() | st.integers(-10**9, 10**9) | st.text(max_size=6)


@st.composite
def sweep_documents(draw):
    """Sweep files near the schema: a base, a grid or cases over real and unknown keys with any values, and
    optional fields of any type; every case is a short run."""
    paper = str(PAPER)
    doc = {"name": draw(st.sampled_from(["s", "s", "s", "", "a/b", "ü"]) | st.text(max_size=4)),
           "base": draw(st.sampled_from([paper, paper, paper, "missing.json", "", "/etc/passwd"])),
           "set": {"experiment.stop_time": 0.01}}
    if draw(st.booleans()):
        keys = draw(st.lists(st.sampled_from(SWEEP_KEYS), min_size=0, max_size=2, unique=True))
        doc["grid"] = {k: draw(st.lists(delays | values, min_size=0, max_size=2)) for k in keys}
    else:
        doc["cases"] = draw(st.lists(st.dictionaries(st.sampled_from(SWEEP_KEYS), delays | values, max_size=2),
                                     max_size=2))
    for key in ("settle_tolerance", "divergence_bound", "storage", "description", "extra"):
        if draw(st.integers(0, 4)) == 0:
            doc[key] = draw(values | st.lists(values, max_size=2))
    if draw(st.integers(0, 5)) == 0:
        doc.pop(draw(st.sampled_from(["name", "base", "set"])))
    return doc


@settings(SETTINGS, max_examples=40)
@given(doc=sweep_documents())
def test_any_sweep_document_is_answered(tmp_path_factory, capsys, fmu_dir, monkeypatch, doc):
    path = written(tmp_path_factory, monkeypatch, "sweep.json", doc)
    work = path.parent
    check_contract(capsys, work, ["--fmu-dir", str(fmu_dir), "sweep", str(path), "--workers", "1", "--quiet",
                                  "--out", str(work / "out")], {"sweep.json"})
