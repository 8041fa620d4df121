"""The pythonfmu contract (components/fmus/pythonfmu_contract.py): each assumption names a test that exists, the
releases are the ones pyproject.toml pins, and an FMU's binary refuses an environment of another release."""
import ast
import os
import re
import subprocess
import sys
from pathlib import Path

import pytest

from components.fmus.pythonfmu_contract import ASSUMPTIONS, RELEASES
from fmu_build.build import build_fmu

ROOT = Path(__file__).resolve().parents[1]


def test_every_assumption_names_a_test_that_exists():
    for assumption in ASSUMPTIONS:
        file, _, name = assumption.test.partition("::")
        tree = ast.parse((ROOT / file).read_text())
        assert name in {n.name for n in ast.walk(tree) if isinstance(n, ast.FunctionDef)}, assumption.test
        for where in assumption.where:
            assert (ROOT / where.split(" (")[0]).is_file(), where


def test_the_releases_are_the_ones_pyproject_pins():
    text = (ROOT / "pyproject.toml").read_text()
    for library, release in RELEASES.values():
        assert f'"{library}=={release}"' in text


_HOST = """
import importlib, os, sys
from fmpy import extract, read_model_description
library = importlib.import_module(sys.argv[2])
library.__version__ = "9.9.9"  # as if the environment had another release
path, version = sys.argv[1], int(sys.argv[3])
md = read_model_description(path)
said = []
if version == 2:
    from fmpy.fmi2 import FMU2Slave
    fmu = FMU2Slave(guid=md.guid, unzipDirectory=extract(path, unzipdir=os.path.abspath("fmu")),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="x")
    fmu.instantiate(loggingOn=False, callbacks=None)
else:
    from fmpy.fmi3 import FMU3Slave
    fmu = FMU3Slave(guid=md.instantiationToken, unzipDirectory=extract(path, unzipdir=os.path.abspath("fmu")),
                    modelIdentifier=md.coSimulation.modelIdentifier, instanceName="x")
    try:
        fmu.instantiate(loggingOn=False, logMessage=lambda env, status, category, message: said.append(message))
    finally:
        print(*said)
"""


@pytest.mark.parametrize("version", [2, 3])
def test_an_fmus_binary_refuses_an_environment_of_another_release(fmu_dir, tmp_path, version):
    """A Python host whose pythonfmu (pythonfmu3) is another release: the FMU runs out of process, on the Python it
    was built from; where HSI_COSIM_OUT_OF_PROCESS=0 forbids that, the instantiation fails with one line naming
    both releases, not with the workarounds silently off."""
    library, release = RELEASES[version]
    path = build_fmu("DelayLine", fmu_dir, fmi_version=version)
    runs = [subprocess.run([sys.executable, "-c", _HOST, str(path), library, str(version)], capture_output=True,
                           text=True, timeout=120, cwd=tmp_path / mode,
                           env={**os.environ, "HSI_COSIM_OUT_OF_PROCESS": mode}) for mode in ("", "0")
            if not (tmp_path / mode).mkdir(exist_ok=True)]
    assert runs[0].returncode == 0, runs[0].stderr[-2000:]
    done = runs[1]
    assert done.returncode != 0
    out = done.stdout + done.stderr
    assert re.search(f"the Python environment of .* has {library} 9.9.9", out), out[-2000:]
    assert f"{library}=={release}" in out, out[-2000:]
