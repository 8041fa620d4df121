"""The out-of-process mode against in process (docs/fmus.md, "Out of process"): wall and CPU time.

    python benchmarks/bench_out_of_process.py [--part cycle|paper|libcosim|all] [--stop-time 10] [--rounds 3]

- cycle: a native C host (benchmarks/native/cycle_host.c) times setReal + doStep + getReal of one DelayLine,
  20,000 cycles, in process and out of process in alternate rounds (ns per cycle, wall and the host thread's CPU);
- paper: ``hsi-cosim run scenarios/paper.json`` (Gauss-Seidel, 1 ms) in process and with every FMU out of
  process: the run's wall time and real-time factor as the master reports them, and the process's wall time;
- libcosim: libcosim's C API (tests/native/cosim_host.c) runs the paper's OSP export (Jacobi: its worker threads
  step the slaves at once, each out of process in a worker of its own), wall and CPU time of the process.
Every round starts new processes, so that each mode pays its own start (Python and the models' imports, per
worker out of process): quoted apart as the run at --stop-time 0.01.
"""
from __future__ import annotations

import argparse
import json
import os
import resource
import subprocess
import sys
import tempfile
import time
import xml.etree.ElementTree as ET
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]
sys.path.insert(0, str(ROOT / "tests"))

from native_hosts import CLEAN, Case, compile_host  # noqa: E402

from fmu_build import build_all, native  # noqa: E402
from hsi_cosim import scenario  # noqa: E402
from hsi_cosim.engine.fmu import interface  # noqa: E402
from hsi_cosim.scenario import ssp_write  # noqa: E402

PAPER = ROOT / "scenarios" / "paper.json"
MODES = {"in process": "0", "out of process": "1"}


def timed(command: list[str], env: dict[str, str]) -> tuple[subprocess.CompletedProcess, float, float]:
    """The process's result, wall time and CPU time (its children's, user and system)."""
    before = resource.getrusage(resource.RUSAGE_CHILDREN)
    wall = time.perf_counter()
    done = subprocess.run(command, env=env, capture_output=True, text=True, timeout=3600)
    wall = time.perf_counter() - wall
    after = resource.getrusage(resource.RUSAGE_CHILDREN)
    assert done.returncode == 0, done.stderr[-2000:]
    return done, wall, (after.ru_utime + after.ru_stime) - (before.ru_utime + before.ru_stime)


def cycle(fmus: Path, tmp: Path, rounds: int) -> None:
    host = tmp / "cycle_host"
    subprocess.run([native.compiler(), "-O2", "-o", str(host), str(ROOT / "benchmarks" / "native" / "cycle_host.c"),
                    "-ldl"], check=True)
    case = Case(next(fmus.glob("DelayLine*.fmu")), tmp)
    refs = {c: ",".join(str(v.valueReference) for v in case.iface.variables.values()
                        if v.causality == c and v.type == "Real") for c in ("input", "output")}
    args = [str(host), str(case.dir), case.id, case.guid, "0.001", "20000", refs["input"], refs["output"]]
    print("\ncycle: setReal + doStep + getReal of a DelayLine (6 channels) from a C host, ns per cycle")
    print(f"{'round':>5} {'mode':>15} {'wall':>10} {'thread CPU':>11}")
    for k in range(rounds):
        for mode, value in MODES.items():
            done, _, _ = timed(args, {**CLEAN, "HSI_COSIM_OUT_OF_PROCESS": value})
            wall, cpu = map(float, done.stdout.split())
            print(f"{k:>5} {mode:>15} {wall:>10.0f} {cpu:>11.0f}")


def paper(fmus: Path, tmp: Path, rounds: int, stop: float) -> None:
    print(f"\npaper: hsi-cosim run scenarios/paper.json, Gauss-Seidel, 1 ms, {stop:g} s")
    print(f"{'round':>5} {'mode':>15} {'stop [s]':>9} {'process wall':>13} {'process CPU':>12} {'run wall':>9} "
          f"{'real time':>10}")
    for k in range(rounds):
        for mode, value in MODES.items():
            for span in (0.01, stop):
                out = tmp / f"paper_{value}_{k}_{span}"
                env = {**os.environ, "HSI_COSIM_FMU_DIR": str(fmus), "HSI_COSIM_OUT_OF_PROCESS": value}
                _, wall, cpu = timed([sys.executable, "-m", "hsi_cosim.cli", "run", str(PAPER), "--stop-time",
                                      str(span), "--no-plots", "--quiet", "--out", str(out)], env)
                summary = json.loads((out / "summary.json").read_text())
                print(f"{k:>5} {mode:>15} {span:>9g} {wall:>12.2f}s {cpu:>11.2f}s {summary['wall_time_s']:>8.2f}s "
                      f"{summary['real_time_factor']:>9.2f}x")


def libcosim(fmus: Path, tmp: Path, rounds: int, stop: float) -> None:
    import libcosimpy

    lib = Path(libcosimpy.__file__).parent / "libcosimc"
    host = compile_host("cosim_host.c", tmp / "cosim_host", str(lib / "libcosimc.so"), f"-Wl,-rpath,{lib}")
    sc = scenario.load(PAPER, {"experiment.algorithm": "jacobi", "experiment.stop_time": stop}, fmus)
    folder = ssp_write.export(sc, tmp / "paper_osp", "osp")
    config = folder / "OspSystemStructure.xml"
    root = ET.parse(config).getroot()
    step = float(next(e.text for e in root.iter() if e.tag.endswith("BaseStepSize")))
    source = next(s.get("source") for s in root.iter() if s.tag.endswith("Simulator") and s.get("name") == "master_arm")
    ref = f"master_arm:{interface(folder / source).variables['X_l[1]'].valueReference}"
    print(f"\nlibcosim: its C API on the paper's OSP export, Jacobi, {step * 1e3:g} ms, {stop:g} s")
    print(f"{'round':>5} {'mode':>15} {'stop [s]':>9} {'wall':>8} {'CPU':>8}")
    for k in range(rounds):
        for mode, value in MODES.items():
            for span in (0.01, stop):
                _, wall, cpu = timed([str(host), str(config), str(max(1, round(span / step))), ref],
                                     {**CLEAN, "HSI_COSIM_OUT_OF_PROCESS": value})
                print(f"{k:>5} {mode:>15} {span:>9g} {wall:>7.2f}s {cpu:>7.2f}s")


def main() -> None:
    parser = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    parser.add_argument("--part", choices=("cycle", "paper", "libcosim", "all"), default="all")
    parser.add_argument("--stop-time", type=float, default=10.0)
    parser.add_argument("--rounds", type=int, default=3)
    args = parser.parse_args()
    print(f"load average at the start: {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory(prefix="bench_oop_") as folder:
        tmp = Path(folder)
        fmus = tmp / "fmus"
        build_all(fmus)
        if args.part in ("cycle", "all"):
            cycle(fmus, tmp, args.rounds)
        if args.part in ("paper", "all"):
            paper(fmus, tmp, args.rounds, args.stop_time)
        if args.part in ("libcosim", "all"):
            libcosim(fmus, tmp, args.rounds, args.stop_time)


if __name__ == "__main__":
    main()
