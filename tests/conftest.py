"""Shared fixtures: FMUs built once per test session into a temporary folder."""
from __future__ import annotations

import atexit
import os
import shutil
import sys
import tempfile
from pathlib import Path

import numpy as np
import pytest
from fmpy import extract, read_model_description
from fmpy.fmi2 import FMU2Slave
from native_hosts import Case, compile_host

from fmu_build import build_all, build_fmu, build_script

_EXIT: dict[str, int] = {}
_TMP: dict[str, Path] = {}


def pytest_configure(config: pytest.Config) -> None:
    """Give the suite a TMPDIR of its own (inherited by every process it starts), so that what the code under
    test leaves in it is seen: the check at the end of the session fails the run for any entry left.
    pytest's own tmp_path folders stay in the system's temporary folder."""
    system = tempfile.gettempdir()
    root = Path(tempfile.mkdtemp(prefix="hsi_cosim_tests_tmp_", dir=system))
    os.environ.setdefault("PYTEST_DEBUG_TEMPROOT", system)
    os.environ["TMPDIR"] = str(root)
    tempfile.tempdir = str(root)
    _TMP["root"] = root


def pytest_sessionfinish(session: pytest.Session, exitstatus: int) -> None:
    _EXIT["status"] = int(exitstatus)


def _left_in_tmpdir() -> list[str]:
    """What the session left in its TMPDIR once every exit handler has run (the folder is removed)."""
    for d in _SLAVE_DIRS:
        shutil.rmtree(d, ignore_errors=True)
    root = _TMP["root"]
    left = sorted(p.name for p in root.iterdir()) if root.is_dir() else []
    shutil.rmtree(root, ignore_errors=True)
    return left


@pytest.hookimpl(trylast=True)
def pytest_unconfigure(config: pytest.Config) -> None:
    """Leave as the hsi-cosim command does, after every report: run the exit handlers (the extracted FMUs
    are removed), then skip the interpreter's teardown, in which pythonfmu 0.7.0's finalizer can abort a
    process whose work is done (docs/fmus.md). A session that left anything in its TMPDIR fails."""
    if "status" in _EXIT:
        atexit._run_exitfuncs()
        left = _left_in_tmpdir()
        if left:
            print(f"TMPDIR check: the tests left {len(left)} entries: {', '.join(left[:10])}", file=sys.stderr)
            _EXIT["status"] = _EXIT["status"] or int(pytest.ExitCode.TESTS_FAILED)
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


# ---- native C hosts (tests/native_hosts.py) -------------------------------------------------------------------

@pytest.fixture(scope="session")
def hosts(tmp_path_factory: pytest.TempPathFactory) -> dict[int, Path]:
    d = tmp_path_factory.mktemp("hosts")
    return {v: compile_host("fmi_host.c", d / f"fmi{v}_host", f"-DHOST_FMI_VERSION={v}", "-ldl", "-lpthread")
            for v in (2, 3)}


@pytest.fixture(scope="module", params=[2, 3], ids=["fmi2", "fmi3"])
def cases(request: pytest.FixtureRequest, fmu_dir: Path, tmp_path_factory: pytest.TempPathFactory) -> list[Case]:
    folder = tmp_path_factory.mktemp(f"native_fmi{request.param}")
    return [Case(p, folder) for p in build_all(fmu_dir, fmi_version=request.param)]


_SLAVE_DIRS: list[str] = []  # folders fmpy extracted for Slave, removed at the end of the session


class Slave:
    """An FMU driven through fmpy.fmi2.FMU2Slave or fmpy.fmi3.FMU3Slave by variable name, collecting its log
    messages. A vector is set and read whole by its base name (FMI 3.0: one array variable)."""

    def __init__(self, path: Path, name: str = "inst") -> None:
        from hsi_cosim.engine.fmu import interface

        self.md = read_model_description(str(path))
        self.fmi3 = self.md.fmiVersion.startswith("3")
        scalars = interface(path).variables
        self.vr = {n: v.valueReference for n, v in scalars.items()}  # FMI 3.0: the elements share their array's
        self.types = {n: v.type for n, v in scalars.items()}
        self.dir = extract(str(path))
        _SLAVE_DIRS.append(self.dir)
        self.messages: list[str] = []
        kwargs = dict(guid=self.md.guid, unzipDirectory=self.dir, modelIdentifier=self.md.coSimulation.modelIdentifier,
                      instanceName=name)
        if self.fmi3:
            from fmpy.fmi3 import FMU3Slave

            self.fmu = FMU3Slave(**kwargs)
            self.fmu.instantiate(loggingOn=True, logMessage=lambda env, status, cat, msg: self.messages.append(
                msg.decode()))
        else:
            self._instantiate2(kwargs)
        self.t = 0.0

    def _instantiate2(self, kwargs: dict) -> None:
        from fmpy import calloc, free
        from fmpy.fmi2 import (
            fmi2CallbackAllocateMemoryTYPE,
            fmi2CallbackFreeMemoryTYPE,
            fmi2CallbackFunctions,
            fmi2CallbackLoggerTYPE,
        )

        self._cb = fmi2CallbackFunctions()
        self._cb.logger = fmi2CallbackLoggerTYPE(lambda env, inst, status, cat, msg: self.messages.append(msg.decode()))
        self._cb.allocateMemory = fmi2CallbackAllocateMemoryTYPE(calloc)
        self._cb.freeMemory = fmi2CallbackFreeMemoryTYPE(free)
        self.fmu = FMU2Slave(**kwargs)
        self.fmu.instantiate(callbacks=self._cb, loggingOn=True)
        self.fmu.setupExperiment(startTime=0.0)

    def names(self, base: str) -> list[str]:
        if base in self.vr:
            return [base]
        out, i = [], 1
        while f"{base}[{i}]" in self.vr:
            out.append(f"{base}[{i}]")
            i += 1
        assert out, f"no variable {base}"
        return out

    def _refs(self, names: list[str]) -> list[int]:
        return [self.vr[names[0]]] if self.fmi3 else [self.vr[n] for n in names]

    def set(self, **values: object) -> None:
        for base, value in values.items():
            names = self.names(base)
            if self.types[names[0]] == "String":
                self.fmu.setString([self.vr[names[0]]], [str(value)])
            else:
                vals = list(map(float, np.broadcast_to(np.asarray(value, dtype=float), (len(names),))))
                (self.fmu.setFloat64 if self.fmi3 else self.fmu.setReal)(self._refs(names), vals)

    def get(self, base: str) -> np.ndarray:
        names = self.names(base)
        if self.fmi3:
            return np.array(self.fmu.getFloat64(self._refs(names), len(names)))
        return np.array(self.fmu.getReal(self._refs(names)))

    def outputs(self) -> np.ndarray:
        """Every output, concatenated."""
        bases = dict.fromkeys(n.split("[")[0] for n in self.vr if self._causality(n) == "output")
        return np.concatenate([self.get(b) for b in bases])

    def _causality(self, name: str) -> str:
        base = name.split("[")[0] if self.fmi3 else name
        return next(v.causality for v in self.md.modelVariables if v.name == base)

    def init(self, **values: object) -> Slave:
        self.set(**values)
        if self.fmi3:
            self.fmu.enterInitializationMode(startTime=0.0)
        else:
            self.fmu.enterInitializationMode()
        self.fmu.exitInitializationMode()
        return self

    def step(self, h: float) -> None:
        self.fmu.doStep(self.t, h)
        self.t += h

    # FMU state, under either version's function names
    def get_state(self) -> object:
        return self.fmu.getFMUState() if self.fmi3 else self.fmu.getFMUstate()

    def set_state(self, state: object) -> None:
        (self.fmu.setFMUState if self.fmi3 else self.fmu.setFMUstate)(state)

    def serialize(self, state: object) -> bytes:
        return (self.fmu.serializeFMUState if self.fmi3 else self.fmu.serializeFMUstate)(state)

    def deserialize(self, data: bytes) -> object:
        return (self.fmu.deserializeFMUState if self.fmi3 else self.fmu.deSerializeFMUstate)(data)

    def free_state(self, state: object) -> None:
        (self.fmu.freeFMUState if self.fmi3 else self.fmu.freeFMUstate)(state)

    def close(self, terminate: bool = True) -> None:
        if getattr(self, "_closed", False):  # a test closed it already (to see what the end sends)
            return
        self._closed = True
        if terminate:
            self.fmu.terminate()
        # keep the library loaded, as hsi_cosim.engine.fmu does
        (self.fmu.fmi3FreeInstance if self.fmi3 else self.fmu.fmi2FreeInstance)(self.fmu.component)


def _slave_factory(fmu_dir: Path, fmi_version: int):
    made: list[Slave] = []

    def make(path_or_name: str | Path, name: str = "inst") -> Slave:
        path = Path(path_or_name)
        if not path.is_file():  # a type name: its default structure
            path = build_fmu(str(path_or_name), fmu_dir, fmi_version=fmi_version)
        s = Slave(path, name)
        made.append(s)
        return s

    return make, made


def _close_all(made: list[Slave]) -> None:
    for s in made:
        # After a fatal error only freeInstance is allowed (pythonfmu crashes in fmi2Terminate).
        s.close(terminate=not any("Fatal" in m for m in s.messages))


@pytest.fixture
def slave(fmu_dir: Path):
    """Make FMI 2.0 slaves: a built-in type by name (its default structure), or an FMU file."""
    make, made = _slave_factory(fmu_dir, 2)
    yield make
    _close_all(made)


@pytest.fixture(params=[2, 3], ids=["fmi2", "fmi3"])
def any_slave(request: pytest.FixtureRequest, fmu_dir: Path):
    """Like ``slave``, once with the FMI 2.0 and once with the FMI 3.0 build of each type."""
    make, made = _slave_factory(fmu_dir, request.param)
    yield make
    _close_all(made)
