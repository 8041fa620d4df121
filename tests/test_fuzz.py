"""Property-based tests of the loader and the CLI: any input ends in a clear answer, never a traceback.

For any JSON document, and for random mutations of paper.json, `validate` and
`run --stop-time 0.01` exit 0 (valid), 2 (bad input, one line) or, for a valid
scenario whose run fails at once (say a gain of 1e300), 1 with the failing
instance named; nothing is written outside --out.
"""
import copy
import json

from hypothesis import HealthCheck, given, settings
from hypothesis import strategies as st

from helpers import SCENARIOS
from hsi_cosim.cli import main

PAPER = json.loads((SCENARIOS / "paper.json").read_text())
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


ALL_PATHS = [p for p in paths(PAPER) if p and p[0] != "choices"]


@st.composite
def mutations(draw):
    """paper.json with one to three values replaced by any JSON value, or deleted."""
    doc = copy.deepcopy(PAPER)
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


@SETTINGS
@given(doc=mutations())
def test_mutations_of_the_paper_scenario_are_answered(tmp_path_factory, capsys, fmu_dir, monkeypatch, doc):
    work = tmp_path_factory.mktemp("mutant")
    monkeypatch.chdir(work)
    path = work / "mutant.json"
    path.write_text(json.dumps(doc))
    out = work / "out"
    base = ["--fmu-dir", str(fmu_dir)]
    answer(work, capsys, [*base, "validate", str(path)])
    code = answer(work, capsys, [*base, "run", str(path), "--stop-time", "0.01", "--out", str(out), "--quiet",
                                 "--no-plots"])
    assert sorted(p.name for p in work.iterdir()) == (["mutant.json", "out"] if code != 2 else ["mutant.json"])
