"""A sweep that survives its interruption: finished cases stored at once and reused bit for bit, SIGINT and
SIGTERM answered (exit 130 or 143, finished cases written, none counted as failed), SIGKILL survived, and no
temporary folder left behind."""
import csv
import json
import os
import signal
import subprocess
import sys
import time
from pathlib import Path

import pytest

from helpers import PAPER
from hsi_cosim.cli import main

CASES = [{"delay_l2r.T": round(0.1 + 0.05 * k, 2)} for k in range(6)]


def sweep_file(tmp_path: Path, stop_time: float, cases: list[dict] = CASES) -> Path:
    path = tmp_path / "resume.json"
    path.write_text(json.dumps({"name": "resume", "base": str(PAPER),
                                "set": {"experiment.stop_time": stop_time}, "cases": cases}))
    return path


def test_a_sweep_run_again_reuses_its_stored_cases_bit_for_bit(tmp_path, fmu_dir, capsys):
    spec, out = sweep_file(tmp_path, 0.5, CASES[:3]), tmp_path / "out"
    argv = ["--fmu-dir", str(fmu_dir), "sweep", str(spec), "--workers", "1", "--out", str(out), "--quiet"]
    assert main(argv) == 0
    first = (out / "sweep.csv").read_bytes()
    stored = sorted((out / "cases").glob("*.json"))
    assert len(stored) == 3
    stored[0].unlink()  # as if the sweep had died before that case finished
    stored[1].write_text("{not json")  # a corrupt entry is not trusted
    capsys.readouterr()
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert "3 of 3 cases on 1 workers" in captured.out and "(1 stored results reused)" in captured.out
    assert "1 stored case results unreadable, from another version or not of the metric schema" in captured.err
    assert (out / "sweep.csv").read_bytes() == first
    assert main(argv) == 0 and "(3 stored results reused)" in capsys.readouterr().out
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["workers"] == 0 and meta["reused"] == 3  # nothing to run: no cluster started
    assert main([*argv, "--fresh"]) == 0 and "reused" not in capsys.readouterr().out
    assert (out / "sweep.csv").read_bytes() == first


def test_a_stored_entry_off_the_metric_schema_or_outside_the_store_is_ignored_and_recomputed(tmp_path, fmu_dir,
                                                                                          capsys):
    spec, out = sweep_file(tmp_path, 0.5, CASES[:3]), tmp_path / "out"
    argv = ["--fmu-dir", str(fmu_dir), "sweep", str(spec), "--workers", "1", "--out", str(out), "--quiet"]
    assert main(argv) == 0
    first = (out / "sweep.csv").read_bytes()
    stored = sorted((out / "cases").glob("*.json"))
    entries = [json.loads(p.read_text()) for p in stored]
    del entries[0]["result"]["bounded"]  # the right key, a metric missing
    entries[1]["result"]["final_tracking_error"] = "small"  # a metric of the wrong type
    for path, entry in zip(stored, entries):
        path.write_text(json.dumps(entry))
    outside = tmp_path / "elsewhere.json"
    outside.write_text(stored[2].read_text())
    stored[2].unlink()
    stored[2].symlink_to(outside)  # a link read through to a file outside the store: never
    capsys.readouterr()
    assert main(argv) == 0
    captured = capsys.readouterr()
    assert "3 stored case results unreadable" in captured.err and len(captured.err.splitlines()) == 1
    assert "(1 stored" not in captured.out and "reused" not in captured.out  # all three ran again
    assert (out / "sweep.csv").read_bytes() == first


def start(tmp_path: Path, fmu_dir: Path, spec: Path, out: Path, temp: Path, quiet: bool = True) -> subprocess.Popen:
    env = {**os.environ, "TMPDIR": str(temp)}
    return subprocess.Popen([sys.executable, "-m", "hsi_cosim.cli", "--fmu-dir", str(fmu_dir), "sweep", str(spec),
                             "--workers", "2", "--out", str(out), *(["--quiet"] if quiet else [])], env=env,
                            stdout=subprocess.PIPE, stderr=subprocess.PIPE, text=True, start_new_session=True)


def wait_for_cases(out: Path, count: int, proc: subprocess.Popen, timeout: float = 240) -> None:
    end = time.monotonic() + timeout
    while len(list((out / "cases").glob("*.json"))) < count:
        assert proc.poll() is None, proc.communicate()
        assert time.monotonic() < end, "no case finished in time"
        time.sleep(0.05)


# SIGTERM and the group are each proven on their own; SIGTERM to the group (timeout, systemd, docker stop) is
# the two together
@pytest.mark.parametrize("signum,whom", [(signal.SIGTERM, "process"), (signal.SIGINT, "group"),
                                         (signal.SIGHUP, "group")],
                         ids=["SIGTERM to the process", "SIGINT to the terminal's group", "SIGHUP to the group"])
def test_a_signal_stops_a_sweep_with_its_finished_cases_written(tmp_path, fmu_dir, signum, whom):
    spec, out, temp = sweep_file(tmp_path, 10.0), tmp_path / "out", tmp_path / "tmp"
    temp.mkdir()
    proc = start(tmp_path, fmu_dir, spec, out, temp)
    wait_for_cases(out, 1, proc)
    (os.killpg if whom == "group" else os.kill)(proc.pid, signum)
    stdout, stderr = proc.communicate(timeout=60)
    assert proc.returncode == 128 + signum, stderr
    assert f"sweep interrupted by {signal.Signals(signum).name}" in stderr and "Traceback" not in stderr, stderr
    meta = json.loads((out / "sweep.json").read_text())
    rows = list(csv.DictReader(open(out / "sweep.csv")))
    assert meta["interrupted"] is True and meta["interrupt_signal"] == signal.Signals(signum).name
    assert 1 <= meta["finished"] == len(rows) < len(CASES) and meta["failed"] == 0
    assert all(r["error"] == "" and float(r["time_reached"]) == 10.0 for r in rows)  # no cancelled case as failed
    assert list(temp.iterdir()) == [], "the sweep left temporary folders"


def test_a_sweep_whose_output_pipes_close_finishes_and_writes_its_results(tmp_path, fmu_dir):
    spec, out, temp = sweep_file(tmp_path, 0.5, CASES[:2]), tmp_path / "out", tmp_path / "tmp"
    temp.mkdir()
    proc = start(tmp_path, fmu_dir, spec, out, temp, quiet=False)
    proc.stdout.close()  # the reader of both pipes goes away (a closed terminal, `| head -0`)
    proc.stderr.close()
    assert proc.wait(timeout=240) == 0
    meta = json.loads((out / "sweep.json").read_text())
    assert meta["finished"] == 2 and not meta["interrupted"] and len(list(csv.DictReader(open(out / "sweep.csv"))))
    assert list(temp.iterdir()) == [], "the sweep left temporary folders"


def test_a_sweep_killed_midway_finishes_only_the_rest_when_run_again(tmp_path, fmu_dir):
    spec, out, temp = sweep_file(tmp_path, 8.0), tmp_path / "out", tmp_path / "tmp"
    temp.mkdir()
    proc = start(tmp_path, fmu_dir, spec, out, temp)
    wait_for_cases(out, 2, proc)
    os.killpg(proc.pid, signal.SIGKILL)  # the sweep and its workers, with no chance to clean up
    proc.communicate(timeout=60)
    done = len(list((out / "cases").glob("*.json")))
    assert 2 <= done < len(CASES)
    again = subprocess.run([sys.executable, "-m", "hsi_cosim.cli", "--fmu-dir", str(fmu_dir), "sweep", str(spec),
                            "--workers", "2", "--out", str(out), "--quiet"], capture_output=True, text=True,
                           timeout=300)
    assert again.returncode == 0, again.stderr
    assert f"({done} stored results reused)" in again.stdout
    resumed = (out / "sweep.csv").read_bytes()
    fresh = tmp_path / "fresh"
    assert main(["--fmu-dir", str(fmu_dir), "sweep", str(spec), "--workers", "2", "--out", str(fresh),
                 "--quiet"]) == 0
    assert resumed == (fresh / "sweep.csv").read_bytes()  # bit for bit the uninterrupted sweep's
