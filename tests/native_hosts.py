"""The native C hosts of the tests (tests/native) and the FMUs they run: compiled here with the system C compiler,
run in a clean environment (``env -i`` with PATH and HOME only: no LD_PRELOAD, no PYTHONPATH, no virtual
environment on PATH), their printed values read back (test_native.py, test_out_of_process.py)."""
from __future__ import annotations

import os
import subprocess
import sys
import sysconfig
from pathlib import Path

import numpy as np
from fmpy import extract

from fmu_build import FMU_TYPES, build_all, native
from hsi_cosim import scenario
from hsi_cosim.engine.fmu import interface, open_instance
from hsi_cosim.scenario import ssp_write

HOSTS = Path(__file__).parent / "native"
STEPS, H = 10, 0.01
CLEAN = {"PATH": "/usr/bin:/bin", "HOME": os.environ.get("HOME", "/root")}


def compile_host(source: str, out: Path, *flags: str) -> Path:
    cc = native.compiler()
    assert cc, "the native-host tests need a C compiler (.ci/run installs gcc)"
    subprocess.run([cc, "-O1", "-o", str(out), str(HOSTS / source), *flags], check=True)
    return out


class Case:
    """One FMU for the host: its extracted folder, identity, and the Real outputs it reads."""

    def __init__(self, path: Path, folder: Path) -> None:
        self.path, self.iface = path, interface(path)
        md = self.iface.model_description
        self.fmi3 = md.fmiVersion.startswith("3")
        self.id = md.coSimulation.modelIdentifier
        self.guid = md.instantiationToken if self.fmi3 else md.guid
        self.dir = Path(extract(str(path), unzipdir=str(folder / path.stem)))
        self.outputs = [n for n, v in self.iface.variables.items() if v.causality == "output" and v.type == "Real"]

    def args(self) -> list[str]:
        """DIR ID GUID STEPS H VR[:N],...: an FMI 3.0 array is one valueReference with its element count."""
        refs: dict[int, int] = {}
        for name in self.outputs:
            vr = self.iface.variables[name].valueReference
            refs[vr] = refs.get(vr, 0) + 1
        vrs = ",".join(f"{vr}:{n}" if self.fmi3 else str(vr) for vr, n in refs.items())
        return [str(self.dir), self.id, self.guid, str(STEPS), repr(H), vrs]

    def reference(self, rates: bool = False) -> np.ndarray:
        """The same calls through our master's FMU instance (a Python host); with ``rates``, the first
        derivatives after the values (as the host's --rates prints them)."""
        inst = open_instance("reference", str(self.path))
        inst.instantiate(0.0, None)
        inst.enter_initialization()
        inst.exit_initialization()
        inst.bind([], self.outputs)
        for k in range(STEPS):
            inst.do_step(k * H, H)
        values = inst.get_outputs().copy()
        if rates:
            values = np.concatenate([values, inst.get_output_rates()])
        inst.close()
        return values


def run_host(host: Path, args: list[str], env: dict[str, str] | None = None,
             prefix: list[str] | None = None) -> subprocess.CompletedProcess:
    return subprocess.run([*(prefix or []), str(host), *args], env=env or CLEAN, capture_output=True, text=True,
                          timeout=600)


def rows(stdout: str) -> dict[tuple[str, int], np.ndarray]:
    out = {}
    for line in stdout.splitlines():
        ident, run, *values = line.split()
        out[ident, int(run)] = np.array([float(v) for v in values])
    return out


def delay_line(fmu_dir: Path, tmp_path: Path) -> Case:
    return Case(build_all(fmu_dir)[FMU_TYPES.index("DelayLine")], tmp_path)


def other_libpython(version: str) -> Path | None:
    """A libpython of ``version`` that is not the one the FMUs were built from (pyenv's, or Debian's), or None."""
    own = Path(sysconfig.get_config_var("LIBDIR") or "/nonexistent").resolve()
    for folder in (Path.home() / ".pyenv" / "versions", Path("/root/.pyenv/versions")):
        for lib in sorted(folder.glob(f"{version}*/lib/libpython{version}.so.1.0")):
            if lib.parent.resolve() != own:
                return lib
    debian = Path(f"/usr/lib/x86_64-linux-gnu/libpython{version}.so.1.0")
    return debian if debian.is_file() and debian.parent.resolve() != own else None


OWN = f"{sys.version_info[0]}.{sys.version_info[1]}"
OTHER = "3.12" if OWN != "3.12" else "3.11"


PAPER_SIGNALS = [("master_arm", f"X_l[{i}]") for i in (1, 2, 3)] + [("swarm_ctrl", f"X_r[{i}]") for i in (1, 2, 3)]


def libcosim_paper(fmu_dir: Path, tmp_path: Path, paper: Path, stop: float, step: float):
    """The C host on libcosimc (libcosimpy's wheel), the paper's Jacobi scenario and the arguments that run its OSP
    export for stop s and read X_l and X_r (tests/native/cosim_host.c): (host, scenario, args)."""
    import xml.etree.ElementTree as ET

    import libcosimpy

    lib = Path(libcosimpy.__file__).parent / "libcosimc"
    host = compile_host("cosim_host.c", tmp_path / "cosim_host", str(lib / "libcosimc.so"), f"-Wl,-rpath,{lib}")
    sc = scenario.load(paper, {"experiment.algorithm": "jacobi", "experiment.stop_time": stop,
                               "experiment.output_interval": step}, fmu_dir)
    folder = ssp_write.export(sc, tmp_path / "paper_osp", "osp")
    config = folder / "OspSystemStructure.xml"
    sources = {s.get("name"): s.get("source") for s in ET.parse(config).getroot().iter()
               if s.tag.endswith("Simulator")}
    refs = [f"{inst}:{interface(folder / sources[inst]).variables[var].valueReference}" for inst, var in PAPER_SIGNALS]
    return host, sc, [str(config), str(round(stop / step)), *refs]
