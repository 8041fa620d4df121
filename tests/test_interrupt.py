"""An interrupted run keeps its results: a real SIGINT or SIGTERM sent to `hsi-cosim run` in a subprocess."""
import json
import os
import signal
import subprocess
import sys
import time

import pytest

from helpers import PAPER
from hsi_cosim.cli import main


def start_run(tmp_path, fmu_dir, *extra: str) -> tuple[subprocess.Popen, object]:
    env = dict(os.environ, TMPDIR=str(tmp_path / "tmp"))
    (tmp_path / "tmp").mkdir()
    err = open(tmp_path / "stderr", "w+")  # read while the run goes on
    proc = subprocess.Popen([sys.executable, "-m", "hsi_cosim.cli", "--fmu-dir", str(fmu_dir), "run",
                             str(PAPER), "--out", str(tmp_path / "out"), *extra],
                            stdout=subprocess.DEVNULL, stderr=err, env=env)
    return proc, err


def wait_for_progress(proc: subprocess.Popen, path, timeout: float = 120.0) -> None:
    """Until the progress bar shows that the time loop runs (tqdm shows it after 1 s of running)."""
    deadline = time.monotonic() + timeout
    while "%|" not in path.read_text():
        assert proc.poll() is None, path.read_text()
        assert time.monotonic() < deadline, "the run never started"
        time.sleep(0.1)


@pytest.mark.parametrize("sig,status", [(signal.SIGINT, 130), (signal.SIGTERM, 143)])
def test_a_signal_ends_the_run_as_a_partial_run(tmp_path, fmu_dir, sig, status):
    proc, err = start_run(tmp_path, fmu_dir, "--storage")
    wait_for_progress(proc, tmp_path / "stderr")
    proc.send_signal(sig)
    assert proc.wait(timeout=120) == status
    text = (tmp_path / "stderr").read_text()
    lines = [line for line in text.replace("\r", "\n").splitlines() if "hsi-cosim" in line]
    assert len(lines) == 1 and lines[0].startswith(f"hsi-cosim: simulation interrupted by {sig.name} at t = ")
    assert "Traceback" not in text and "Error" not in text
    summary = json.loads((tmp_path / "out" / "summary.json").read_text())
    assert summary["partial"] and summary["interrupted"] and summary["interrupt_signal"] == sig.name
    assert 0 < summary["time_reached"] < 140 and summary["error"] is None and "paper_checks" not in summary
    rows = (tmp_path / "out" / "results.csv").read_text().splitlines()
    assert rows[0].endswith('"storage.V","storage.W","storage.E"')
    assert float(rows[-1].split(",")[0]) == pytest.approx(summary["time_reached"])  # kept up to the last point
    assert list((tmp_path / "tmp").iterdir()) == []  # the extracted FMUs are removed


def test_an_existing_file_as_out_is_refused_before_the_run(tmp_path, fmu_dir, capsys):
    target = tmp_path / "results.txt"
    target.write_text("precious")
    assert main(["--fmu-dir", str(fmu_dir), "run", str(PAPER), "--out", str(target)]) == 2
    err = capsys.readouterr().err
    assert err == f"hsi-cosim: error: --out: {target}: exists and is not a folder\n"
    assert target.read_text() == "precious"


def test_a_signal_while_the_results_are_written_is_answered(tmp_path, fmu_dir, capsys, monkeypatch):
    """Not dropped (exit 0) and not a traceback: exit 143, the results written in full, one line saying so."""
    from hsi_cosim.studies import run

    written = run.write_outputs

    def write_with_a_signal(*args, **kwargs):
        os.kill(os.getpid(), signal.SIGTERM)  # arrives while the files are written
        return written(*args, **kwargs)

    monkeypatch.setattr(run, "write_outputs", write_with_a_signal)
    out = tmp_path / "out"
    code = main(["--fmu-dir", str(fmu_dir), "run", str(PAPER), "--stop-time", "0.5", "--out",
                 str(out), "--quiet", "--no-plots"])
    err = capsys.readouterr().err
    assert code == 143 and err == "hsi-cosim: interrupted by SIGTERM after the run; its results are written in full\n"
    summary = json.loads((out / "summary.json").read_text())
    assert summary["time_reached"] == 0.5 and not summary["partial"]
    assert len((out / "results.csv").read_text().splitlines()) == 12


def test_a_signal_after_the_command_has_returned_is_no_traceback():
    """Ctrl-C between the command's end and the process's exit: exit 130, nothing on stderr but the result."""
    paper = str(PAPER)
    code = ("import os, signal, hsi_cosim.cli as cli; run = cli.main; "
            f"cli.main = lambda: (run(['validate', {paper!r}]), os.kill(os.getpid(), signal.SIGINT))[0]; "
            "cli.entry()")
    done = subprocess.run([sys.executable, "-c", code], capture_output=True, text=True, timeout=120)
    assert done.returncode == 130 and "Traceback" not in done.stderr and "valid" in done.stdout, done.stderr
