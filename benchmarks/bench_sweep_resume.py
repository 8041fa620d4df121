"""A sweep killed with SIGKILL after half its cases, run again: how long the rest takes, and whether its
sweep.csv is the uninterrupted sweep's, byte for byte.

    python benchmarks/bench_sweep_resume.py [--cases 8] [--workers 2] [--stop-time 140]

Prints the wall time of the uninterrupted sweep, of the killed one up to the kill, and of the run that
finishes it, and the ratio of the last to the first.
"""
from __future__ import annotations

import argparse
import json
import os
import signal
import subprocess
import sys
import tempfile
import time
from pathlib import Path

ROOT = Path(__file__).resolve().parents[1]


def sweep(spec: Path, out: Path, workers: int) -> subprocess.Popen:
    return subprocess.Popen([sys.executable, "-m", "hsi_cosim.cli", "sweep", str(spec), "--workers", str(workers),
                             "--out", str(out), "--quiet"], stdout=subprocess.DEVNULL, stderr=subprocess.PIPE,
                            text=True, start_new_session=True)


def main() -> None:
    ap = argparse.ArgumentParser(description=__doc__.splitlines()[0])
    ap.add_argument("--cases", type=int, default=8)
    ap.add_argument("--workers", type=int, default=2)
    ap.add_argument("--stop-time", type=float, default=140.0)
    args = ap.parse_args()
    print(f"load average {os.getloadavg()[0]:.2f}")
    with tempfile.TemporaryDirectory(prefix="hsi_bench_resume_") as tmp:
        work = Path(tmp)
        spec = work / "resume.json"
        spec.write_text(json.dumps({"name": "resume", "base": str(ROOT / "scenarios" / "paper.json"),
                                    "set": {"experiment.stop_time": args.stop_time},
                                    "cases": [{"delay_l2r.T": round(0.05 + 0.05 * k, 2)} for k in range(args.cases)]}))
        t0 = time.perf_counter()
        proc = sweep(spec, work / "whole", args.workers)
        assert proc.wait() == 0, proc.stderr.read()
        whole = time.perf_counter() - t0
        t0 = time.perf_counter()
        proc = sweep(spec, work / "killed", args.workers)
        while len(list((work / "killed" / "cases").glob("*.json"))) < args.cases // 2:
            time.sleep(0.02)
        os.killpg(proc.pid, signal.SIGKILL)
        proc.wait()
        killed = time.perf_counter() - t0
        done = len(list((work / "killed" / "cases").glob("*.json")))
        t0 = time.perf_counter()
        proc = sweep(spec, work / "killed", args.workers)
        assert proc.wait() == 0, proc.stderr.read()
        rest = time.perf_counter() - t0
        same = (work / "whole" / "sweep.csv").read_bytes() == (work / "killed" / "sweep.csv").read_bytes()
    print(f"{args.cases} cases of {args.stop_time:g} s on {args.workers} workers")
    print(f"uninterrupted sweep          {whole:7.1f} s")
    print(f"killed after {done} cases stored  {killed:7.1f} s")
    print(f"run again (the other {args.cases - done})    {rest:7.1f} s = {rest / whole:.2f} of the uninterrupted")
    print(f"sweep.csv identical to the uninterrupted sweep's: {same}")


if __name__ == "__main__":
    main()
