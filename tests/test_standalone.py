"""Each FMU runs its own bundled code, whatever else its host has loaded (a plain FMPy process)."""
import os
import shutil
import subprocess
import sys
import zipfile
from pathlib import Path

import pytest

from fmu_build import FMU_TYPES, build_all, build_fmu
from fmu_build.build import COMPONENTS_DIR

# Run in a fresh interpreter in which the project cannot be imported, as on a machine without it.
HOST = '''
import importlib.abc, sys
class NotInstalled(importlib.abc.MetaPathFinder):
    def find_spec(self, name, path=None, target=None):
        if name.split(".")[0] in ("components", "fmu_build", "hsi_cosim"):
            raise ImportError(name + " is not installed on this host")
if "--without-project" in sys.argv:
    sys.meta_path.insert(0, NotInstalled())
import fmpy
import numpy
for path in [a for a in sys.argv[1:] if not a.startswith("--")]:
    r = fmpy.simulate_fmu(path, stop_time=0.05, output_interval=0.01)
    name = r.dtype.names[1]
    print(path.rsplit("/", 1)[-1], len(r), name, repr(float(numpy.ravel(r[name][-1])[0])))  # FMI 3.0: an array
# A normal exit: the FMUs' loader ends pythonfmu's exit-time finalizer safely (docs/fmus.md, Native hosts).
'''


def host(*args: str, tmpdir: Path | None = None) -> subprocess.CompletedProcess:
    """The plain FMPy host on FMU files; ``tmpdir``: its TMPDIR (FMPy leaves an FMU it could not instantiate
    extracted there)."""
    env = None if tmpdir is None else {**os.environ, "TMPDIR": str(tmpdir)}
    return subprocess.run([sys.executable, "-c", HOST, *map(str, args)], capture_output=True, text=True, timeout=300,
                          env=env)


def results(done: subprocess.CompletedProcess) -> list[str]:
    """The host's lines of results (simulate_fmu prints the FMUs' warnings, e.g. a DeviceBridge's, beside them)."""
    return [line for line in done.stdout.splitlines() if line.split()[0].endswith(".fmu")]


def test_every_fmu_type_one_after_another_without_the_project(fmu_dir):
    paths = build_all(fmu_dir)
    # The DelayLine first: FMPy deletes its folder after the run; the MasterArm must not need it.
    done = host("--without-project", *paths, paths[0])
    assert done.returncode == 0, done.stderr[-2000:]
    lines = results(done)
    assert [line.split()[0] for line in lines] == [p.name for p in paths] + [paths[0].name]
    assert all(line.split()[1] == "6" for line in lines)  # 0 .. 0.05 s every 0.01 s
    assert len(paths) == len(FMU_TYPES)


def test_fmi2_and_fmi3_builds_side_by_side_without_the_project(fmu_dir):
    fmi2, fmi3 = build_all(fmu_dir), build_all(fmu_dir, fmi_version=3)
    interleaved = [p for pair in zip(fmi3, fmi2) for p in pair]
    done = host("--without-project", *interleaved)
    assert done.returncode == 0, done.stderr[-2000:]
    lines = results(done)
    assert [line.split()[0] for line in lines] == [p.name for p in interleaved]
    assert all(line.split()[1] == "6" for line in lines)
    # each FMI 3.0 build's first output ends where its FMI 2.0 twin's first element does
    first = {line.split()[0]: (line.split()[2], line.split()[3]) for line in lines}
    for a, b in zip(fmi3, fmi2):
        name3, value3 = first[a.name]
        name2, value2 = first[b.name]
        assert value3 == value2 and name2.startswith(name3), (a.name, name3, name2)


def test_a_plain_fmpy_script_running_every_type_exits_normally(fmu_dir):
    """pythonfmu's library alone aborted 10 of 20 such exits (docs/fmus.md); through the loader none may."""
    paths = build_all(fmu_dir)
    for _ in range(4):
        done = host(*paths)
        assert done.returncode == 0, done.stderr[-2000:]
        assert len(results(done)) == len(paths)


def changed_components(tmp_path: Path, old: str, new: str) -> Path:
    """A copy of the model library with one line of components/delay.py changed."""
    copy = tmp_path / "components"
    shutil.copytree(COMPONENTS_DIR, copy, ignore=shutil.ignore_patterns("__pycache__"))
    source = copy / "delay.py"
    text = source.read_text()
    assert old in text
    source.write_text(text.replace(old, new))
    return copy


def test_two_builds_of_one_type_each_run_their_own_code(fmu_dir, tmp_path):
    ours = build_fmu("DelayLine", fmu_dir)
    offset = changed_components(tmp_path, "            out[:] = self._rows[i]\n",
                                "            out[:] = self._rows[i] + 1000.0\n")
    theirs = build_fmu("DelayLine", tmp_path / "fmus", components_dir=offset)
    done = host("--without-project", ours, theirs, ours)
    assert done.returncode == 0, done.stderr[-2000:]
    finals = [float(line.split()[3]) for line in results(done)]
    assert finals == [0.0, 1000.0, 0.0]


@pytest.mark.parametrize("project", ["--with-project", "--without-project"])
def test_a_broken_bundle_fails_even_where_the_project_is_installed(fmu_dir, tmp_path, project):
    """An FMU whose bundled delay.py raises at import fails: it never falls back on the host's components."""
    good = build_fmu("DelayLine", fmu_dir)
    broken = tmp_path / good.name
    with zipfile.ZipFile(good) as src, zipfile.ZipFile(broken, "w") as dst:
        for item in src.infolist():
            data = src.read(item)
            if item.filename.startswith("resources/hsi_components_") and item.filename.endswith("/delay.py"):
                data = b"raise ImportError('the bundled delay.py is broken')\n" + data
            dst.writestr(item, data)
    done = host(project, broken, tmpdir=tmp_path)
    assert done.returncode != 0 and "Failed to instantiate" in done.stderr, done.stderr[-2000:]
