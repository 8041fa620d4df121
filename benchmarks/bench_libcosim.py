"""Our master against libcosim on the same OSP export, in one process, Jacobi: wall and CPU time.

    python benchmarks/bench_libcosim.py [--scenario scenarios/paper.json] [--stop-time 140] [--rounds 2]

Both masters run the same FMUs (the OSP export of the scenario, Jacobi, its
communication step); the rounds alternate between them, so that a change of
the machine's load affects both alike. CPU time is the process's (libcosim
steps its simulators from worker threads).
"""
from __future__ import annotations

import argparse
import os
import sys
import tempfile
import time
from pathlib import Path

from hsi_cosim import scenario
from hsi_cosim.scenario import ssp_write
from hsi_cosim.studies.run import simulate

ROOT = Path(__file__).resolve().parents[1]


def ours(sc: scenario.Scenario) -> tuple[float, float]:
    wall, cpu = time.perf_counter(), time.process_time()
    result = simulate(sc)
    assert not result.info.partial, result.info.error
    return time.perf_counter() - wall, time.process_time() - cpu


def libcosim(osp: Path, steps: int) -> tuple[float, float]:
    from libcosimpy.CosimExecution import CosimExecution
    from libcosimpy.CosimLogging import CosimLogLevel, log_output_level

    log_output_level(CosimLogLevel.WARNING)
    wall, cpu = time.perf_counter(), time.process_time()
    execution = CosimExecution.from_osp_config_file(str(osp / "OspSystemStructure.xml"))
    execution.simulate_until(int(round(steps * 1e9 * execution_step(osp))))
    return time.perf_counter() - wall, time.process_time() - cpu


def execution_step(osp: Path) -> float:
    text = (osp / "OspSystemStructure.xml").read_text()
    return float(text.split("<BaseStepSize>")[1].split("<")[0])


def main() -> None:
    p = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    p.add_argument("--scenario", default=str(ROOT / "scenarios" / "paper.json"))
    p.add_argument("--stop-time", type=float, default=140.0)
    p.add_argument("--rounds", type=int, default=2)
    args = p.parse_args()
    print(f"load average at the start: {os.getloadavg()[0]:.2f}")
    sc = scenario.load(args.scenario, {"experiment.algorithm": "jacobi", "experiment.stop_time": args.stop_time})
    osp = ssp_write.export(sc, Path(tempfile.mkdtemp(prefix="hsi_bench_")) / "osp", "osp")
    for k in range(args.rounds):
        w1, c1 = ours(sc)
        w2, c2 = libcosim(osp, sc.experiment.steps)
        print(f"round {k + 1}: ours wall {w1:.1f} s CPU {c1:.1f} s; libcosim wall {w2:.1f} s CPU {c2:.1f} s; "
              f"libcosim / ours: wall {w2 / w1:.2f}, CPU {c2 / c1:.2f}")


if __name__ == "__main__":
    main()
    sys.stdout.flush()
    os._exit(0)  # as hsi-cosim: pythonfmu's exit-time finalizer can abort a normal exit (docs/fmus.md)
