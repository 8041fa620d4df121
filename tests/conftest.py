"""Shared fixtures: FMUs built once per test session into a temporary folder."""
from __future__ import annotations

import atexit
import os
import sys
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave

from fmu_build import build_all, build_script, fmu_filename

ROOT = Path(__file__).resolve().parents[1]
SCENARIOS = ROOT / "scenarios"


_EXIT: dict[str, int] = {}


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    _EXIT["status"] = int(exitstatus)


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config: pytest.Config) -> None:
    """Leave as the hsi-cosim command does, after every report: run the exit handlers (the extracted FMUs
    are removed), then skip the interpreter's teardown, in which pythonfmu 0.7.0's finalizer can abort a
    process whose work is done (docs/fmus.md)."""
    if "status" in _EXIT:
        atexit._run_exitfuncs()
        sys.stdout.flush()
        sys.stderr.flush()
        os._exit(_EXIT["status"])


@pytest.fixture(scope="session")
def fmu_dir(tmp_path_factory: pytest.TempPathFactory) -> Path:
    d = tmp_path_factory.mktemp("fmus")
    build_all(d)
    return d


@pytest.fixture(scope="session")
def test_fmus(fmu_dir: Path) -> dict[str, Path]:
    here = Path(__file__).parent / "fmus"
    return {p.stem: build_script(p, fmu_dir) for p in sorted(here.glob("hsi_test_*.py"))}


class Slave:
    """An FMU driven through fmpy.fmi2.FMU2Slave by variable name, collecting its log messages."""

    def __init__(self, path: Path, name: str = "inst") -> None:
        from fmpy import calloc, free
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )

        self.md = read_model_description(str(path))
        self.vr = {v.name: v.valueReference for v in self.md.modelVariables}
        self.types = {v.name: v.type for v in self.md.modelVariables}
        self.dir = extract(str(path))
        self.messages: list[str] = []
        self._cb = fmi2CallbackFunctions()
        self._cb.logger = fmi2CallbackLoggerTYPE(lambda env, inst, status, cat, msg: self.messages.append(msg.decode()))
        self._cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu = FMU2Slave(guid=self.md.guid, unzipDirectory=self.dir,
                             modelIdentifier=self.md.coSimulation.modelIdentifier, instanceName=name)
        self.fmu.instantiate(callbacks=self._cb, loggingOn=True)
        self.fmu.setupExperiment(startTime=0.0)
        self.t = 0.0

    def names(self, base: str) -> list[str]:
        if base in self.vr:
            return [base]
        out, i = [], 1
        while f"{base}[{i}]" in self.vr:
            out.append(f"{base}[{i}]")
            i += 1
        assert out, f"no variable {base}"
        return out

    def set(self, **values: object) -> None:
        for base, value in values.items():
            names = self.names(base)
            if self.types[names[0]] == "String":
                self.fmu.setString([self.vr[names[0]]], [str(value)])
            else:
                vals = np.broadcast_to(np.asarray(value, dtype=float), (len(names),))
                self.fmu.setReal([self.vr[n] for n in names], list(map(float, vals)))

    def get(self, base: str) -> np.ndarray:
        return np.array(self.fmu.getReal([self.vr[n] for n in self.names(base)]))

    def init(self, **values: object) -> Slave:
        self.set(**values)
        self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        return self

    def step(self, h: float) -> None:
        self.fmu.doStep(self.t, h)
        self.t += h

    def close(self, terminate: bool = True) -> None:
        if terminate:
            self.fmu.terminate()
        self.fmu.fmi2FreeInstance(self.fmu.component)  # keep the library loaded, as hsi_cosim.engine.fmu does


@pytest.fixture
def slave(fmu_dir: Path):
    made: list[Slave] = []

    def make(path_or_name: str | Path, name: str = "inst") -> Slave:
        path = Path(path_or_name)
        if not path.is_file():  # a type name: its default structure
            path = fmu_dir / fmu_filename(str(path_or_name))
        s = Slave(path, name)
        made.append(s)
        return s

    yield make
    for s in made:
        # After fmi2Fatal only fmi2FreeInstance is allowed (pythonfmu crashes in fmi2Terminate).
        s.close(terminate=not any("Fatal" in m for m in s.messages))
