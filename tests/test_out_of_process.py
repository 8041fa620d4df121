"""The out-of-process mode (docs/fmus.md, "Out of process"): each instance's model in a worker process of its own,
every FMI call forwarded to it over a socket pair. In native C hosts, libcosim's C API and FMPy (our master) it
answers as in process, bit for bit, and the host survives whatever its worker does."""
from __future__ import annotations

import json
import os
import re
import signal
import subprocess
import sys
import time
from pathlib import Path

import numpy as np
import pytest
from fmpy.fmi1 import FMICallException
from native_hosts import CLEAN, STEPS, delay_line, libcosim_paper, rows, run_host

from conftest import Slave
from fmu_build import build_fmu, build_script
from helpers import PAPER, ROOT
from hsi_cosim import scenario

OUT = {**CLEAN, "HSI_COSIM_OUT_OF_PROCESS": "1"}
WORKER = re.compile(r"out of process: worker pid (\d+)")


def test_every_type_twice_at_once_from_threads_out_of_process_as_in_process(hosts, cases):
    """Every FMU at once, each in a thread of one C host that instantiates it twice, one run after the other:
    each instance in a worker of its own, its values those of our master in process, bit for bit."""
    args = ["--threads", "--runs", "2", *sum((c.args() for c in cases), [])]
    done = run_host(hosts[3 if cases[0].fmi3 else 2], args, env=OUT)
    assert done.returncode == 0, done.stderr[-3000:]
    got = rows(done.stdout)
    for case in cases:
        assert np.array_equal(got[case.id, 0], case.reference()), case.id
        assert np.array_equal(got[case.id, 1], case.reference()), case.id
    assert len(WORKER.findall(done.stderr)) == 2 * len(cases), done.stderr[-2000:]


def test_a_host_that_forks_leaves_its_workers_alone(hosts, cases):
    """Five forks while two threads step FMUs out of process: each child runs an FMU of its own (a new worker)
    and the parent's instances go on, their workers untouched by the children."""
    first, second = (next(c for c in cases if c.id == ident) for ident in ("SwarmController", "HumanOperator"))
    args = [*first.args(), *second.args()]
    args[3] = args[9] = "3000"
    done = run_host(hosts[3 if first.fmi3 else 2], ["--threads", "--fork", str(STEPS), *args], env=OUT)
    assert done.returncode == 0, done.stderr[-3000:]
    children = [line for line in done.stdout.splitlines() if line.startswith("SwarmController -1 ")]
    expected = first.reference()
    assert len(children) == 5
    assert all(np.array_equal([float(v) for v in line.split()[2:]], expected) for line in children)


@pytest.mark.parametrize("version", [2, 3])
def test_our_master_runs_the_paper_out_of_process_bit_for_bit(fmu_dir, tmp_path, version):
    """hsi-cosim run (FMPy) with every FMU of the paper out of process: results.csv equal to the in-process run's."""
    results = []
    for mode in ("0", "1"):
        out = tmp_path / f"run{mode}"
        env = {**os.environ, "HSI_COSIM_FMU_DIR": str(fmu_dir), "HSI_COSIM_OUT_OF_PROCESS": mode}
        done = subprocess.run([sys.executable, "-m", "hsi_cosim.cli", "run", str(PAPER), "--stop-time", "0.3",
                               "--no-plots", "--quiet", "--fmi-version", str(version), "--out", str(out)],
                              env=env, capture_output=True, text=True, cwd=ROOT, timeout=600)
        assert done.returncode == 0, done.stderr[-3000:]
        results.append((out / "results.csv").read_text())
    assert results[0] == results[1]


def test_fmu_states_and_strings_out_of_process_as_in_process(fmu_dir, monkeypatch):
    """getFMUstate, serialize, deserialize, setFMUstate (the worker's states, opaque to the host), a String
    parameter and a status query through FMPy: the same answers as in process."""
    path = build_fmu("HumanOperator", fmu_dir)
    answers = []
    for mode in ("0", "1"):
        monkeypatch.setenv("HSI_COSIM_OUT_OF_PROCESS", mode)
        s = Slave(path).init()
        for _ in range(5):
            s.step(0.01)
        state = s.get_state()
        data = s.serialize(state)
        s.step(0.01)
        once = s.outputs()
        for _ in range(4):
            s.step(0.01)
        s.set_state(s.deserialize(data))
        s.t = 0.05
        s.step(0.01)
        assert np.array_equal(s.outputs(), once)  # from the state restored, the same step again
        s.set_state(state)
        s.fmu.freeFMUstate(state)
        strings = [v.valueReference for v in s.md.modelVariables if v.type == "String"]
        text = s.fmu.getString(strings)
        last = s.fmu.getRealStatus(2)  # fmi2LastSuccessfulTime
        s.fmu.terminate()
        s.fmu.freeInstance()
        answers.append((data, once, text, last))
    inside, outside = answers
    assert inside[0] == outside[0] and inside[2] == outside[2] and inside[3] == outside[3] == pytest.approx(0.06)
    assert np.array_equal(inside[1], outside[1]) and len(inside[2]) > 0


@pytest.fixture(scope="module")
def fault_fmu(fmu_dir: Path) -> Path:
    return build_script(Path(__file__).parent / "fmus" / "hsi_test_fault.py", fmu_dir)


@pytest.mark.parametrize("fault,cause", [(1, r"was killed by signal 11 \(Segmentation fault\) during fmi2DoStep"),
                                         (2, r"did not answer fmi2DoStep within 1 s and was killed"),
                                         (3, r"exited with status 3 during fmi2DoStep")],
                         ids=["crash", "hang", "exit"])
def test_a_worker_that_crashes_hangs_or_exits_is_fatal_with_one_line(fault_fmu, monkeypatch, fault, cause):
    """FMPy's process survives: doStep answers Fatal, one line names the worker and the cause, and the instance
    can still be freed."""
    monkeypatch.setenv("HSI_COSIM_OUT_OF_PROCESS", "1")
    monkeypatch.setenv("HSI_COSIM_WORKER_TIMEOUT", "1")
    s = Slave(fault_fmu).init(fault=float(fault), fault_at=0.05, u=1.0)
    for _ in range(5):
        s.step(0.01)
    assert s.get("y")[0] == pytest.approx(0.05)
    with pytest.raises(FMICallException, match="fatal"):
        s.step(0.01)
    lost = [m for m in s.messages if "worker (pid" in m]
    assert len(lost) == 1 and re.search(cause, lost[0]), s.messages
    with pytest.raises(FMICallException):
        s.get("y")  # the instance is lost: Fatal, and no second line
    assert len([m for m in s.messages if "worker (pid" in m]) == 1
    s.fmu.freeInstance()


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("set_between", [False, True], ids=["nothing between", "a deferred set between"])
def test_a_worker_killed_between_calls_is_named_at_the_next_call(fmu_dir, version, monkeypatch, set_between):
    """SIGKILL to the worker while the host waits between steps: the next call is Fatal and says so. A set of a
    list the worker served directly before answers OK at once and travels with the next call (wire.h, deferred
    sets): the doStep after it is that call."""
    monkeypatch.setenv("HSI_COSIM_OUT_OF_PROCESS", "1")
    s = Slave(build_fmu("DelayLine", fmu_dir, fmi_version=version)).init(u=1.0)
    s.step(0.01)
    s.set(u=2.0)  # served directly: the list remembered
    pid = int(next(WORKER.search(m).group(1) for m in s.messages if WORKER.search(m)))
    os.kill(pid, signal.SIGKILL)
    if set_between:
        s.set(u=3.0)  # deferred: no exchange with the dead worker
    with pytest.raises(Exception, match="(?i)fatal"):
        s.step(0.01)
    function = "fmi3DoStep" if version == 3 else "fmi2DoStep"
    assert any(f"worker (pid {pid}) was killed by signal 9 (Killed) during {function}" in m for m in s.messages)
    s.fmu.freeInstance()


@pytest.mark.parametrize("version", [2, 3])
def test_deferred_sets_take_effect_in_order_in_each_phase(fmu_dir, version, monkeypatch):
    """A DelayLine's y follows u in Initialization Mode and not after: the same values out of process, where each
    set after the first goes with the get or doStep that follows it, as in process."""
    path = build_fmu("DelayLine", fmu_dir, fmi_version=version)
    seen = {}
    for mode in ("0", "1"):
        monkeypatch.setenv("HSI_COSIM_OUT_OF_PROCESS", mode)
        s = Slave(path, f"deferred{mode}")
        s.set(T=0.01)
        s.fmu.enterInitializationMode(**({"startTime": 0.0} if version == 3 else {}))
        got = []
        for u in (1.0, 2.0, 2.5):
            s.set(u=u)
            got.append(s.get("y").tolist())
        s.fmu.exitInitializationMode()
        for k in range(4):
            s.set(u=3.0 + k)
            s.set(u=4.0 + k)  # two sets before one call: both carried, in order
            s.step(0.005)
            got.append(s.get("y").tolist())
        seen[mode] = got
        s.close()
    assert seen["1"] == seen["0"]
    # y follows u while initializing; then y(t) = u(t - T) of the last of each two sets (3 + k, then 4 + k)
    assert seen["0"][:3] == [[1.0] * 6, [2.0] * 6, [2.5] * 6]
    assert seen["0"][3:] == [[2.5] * 6, [4.0] * 6, [5.0] * 6, [6.0] * 6]


def test_an_out_of_process_instantiation_that_fails_says_why_in_one_line(hosts, fmu_dir, tmp_path):
    """A model script that is missing (the worker refuses it, as in process) and a worker that cannot start
    (HSI_COSIM_PYTHON names nothing): one line each, a NULL instance, the host goes on."""
    case = delay_line(fmu_dir, tmp_path)
    script = next((case.dir / "resources").glob("hsi_delay_line*.py"))
    moved = script.with_suffix(".gone")
    script.rename(moved)
    missing = run_host(hosts[2], [*case.args()], env=OUT)
    moved.rename(script)
    nowhere = run_host(hosts[2], [*case.args()], env={**OUT, "HSI_COSIM_PYTHON": str(tmp_path / "none")})
    for done, said in ((missing, "is missing (the model's script)"), (nowhere, "out of process: ")):
        logged = [line for line in done.stderr.splitlines() if line.startswith("[DelayLine] status 3")]
        assert done.returncode == 0 and done.stdout == "" and len(logged) == 1 and said in logged[0], done.stderr


def test_libcosim_c_api_runs_the_paper_out_of_process_as_in_process(fmu_dir, tmp_path):
    """libcosim's C API steps the OSP export's slaves from its worker threads (Jacobi): with each instance in a
    worker of its own they step in parallel; X_l and X_r over 1 s equal the in-process run's bit for bit."""
    stop, step = 1.0, 0.005
    host, _, args = libcosim_paper(fmu_dir, tmp_path, PAPER, stop, step)
    runs = [run_host(host, args, env=env) for env in (CLEAN, OUT)]
    for done in runs:
        assert done.returncode == 0, done.stderr[-3000:]
    assert runs[0].stdout == runs[1].stdout and len(runs[0].stdout.splitlines()) == round(stop / step)


def children(pid: int) -> list[int]:
    """The live (not zombie) child processes of pid."""
    found = []
    for stat in Path("/proc").glob("[0-9]*/stat"):
        try:
            fields = stat.read_text().rsplit(")", 1)[1].split()
        except OSError:
            continue
        if int(fields[1]) == pid and fields[0] != "Z":
            found.append(int(stat.parent.name))
    return found


def alive(pid: int) -> bool:
    try:
        return Path(f"/proc/{pid}/stat").read_text().rsplit(")", 1)[1].split()[0] != "Z"
    except OSError:
        return False


def wait_for(condition, seconds: float) -> bool:
    deadline = time.monotonic() + seconds
    while time.monotonic() < deadline:
        if condition():
            return True
        time.sleep(0.05)
    return condition()


def test_the_workers_end_with_their_host_however_it_ends(hosts, fmu_dir, tmp_path):
    """A C host killed (SIGKILL) mid-run: its workers see their socket close, free their instance (a model that
    drives hardware leaves it safe there) and exit within seconds, not left running."""
    case = delay_line(fmu_dir, tmp_path)
    args = case.args()
    args[3] = "100000000"
    host = subprocess.Popen([str(hosts[2]), "--quiet", *args], env=OUT, stdout=subprocess.DEVNULL,
                            stderr=subprocess.DEVNULL)
    try:
        assert wait_for(lambda: children(host.pid), 60), "no worker started"
        time.sleep(0.5)  # stepping
        workers = children(host.pid)
        host.kill()
        host.wait(10)
        assert wait_for(lambda: not any(alive(p) for p in workers), 10), workers
    finally:
        host.kill()


def test_an_interrupted_run_out_of_process_keeps_its_results_and_leaves_no_worker(fmu_dir, tmp_path):
    """Ctrl-C (SIGINT) to hsi-cosim run with every FMU out of process: the workers, in a process group of their
    own, do not see it; the master names the signal, writes its summary, frees the instances, and the workers
    end."""
    out = tmp_path / "run"
    env = {**os.environ, "HSI_COSIM_FMU_DIR": str(fmu_dir), "HSI_COSIM_OUT_OF_PROCESS": "1"}
    run = subprocess.Popen([sys.executable, "-m", "hsi_cosim.cli", "run", str(PAPER), "--stop-time", "600",
                            "--no-plots", "--quiet", "--out", str(out)], env=env, cwd=ROOT, stdout=subprocess.PIPE,
                           stderr=subprocess.PIPE, text=True)
    try:
        count = len(scenario.load(PAPER).instances)
        assert wait_for(lambda: len(children(run.pid)) >= count, 120), "the workers did not start"
        workers = children(run.pid)
        time.sleep(4.0)  # initializing or stepping
        run.send_signal(signal.SIGINT)
        stdout, stderr = run.communicate(timeout=60)
    finally:
        run.kill()
    assert run.returncode != 0 and "SIGINT" in stderr, stderr[-2000:]
    summary = json.loads((out / "summary.json").read_text())
    assert summary["interrupted"] and summary["interrupt_signal"] == "SIGINT"
    assert wait_for(lambda: not any(alive(p) for p in workers), 10), workers


@pytest.mark.filterwarnings("ignore:the state is about to fail")
def test_a_reset_and_a_failing_step_answer_out_of_process_as_in_process(test_fmus, monkeypatch):
    """fmi2Reset (a new slave in the worker, served as at instantiation) and a doStep that raises: the same
    values, the same status and the same log lines as in process."""
    seen = []
    for mode in ("0", "1"):
        monkeypatch.setenv("HSI_COSIM_OUT_OF_PROCESS", mode)
        s = Slave(test_fmus["hsi_test_integrator"]).init(u=2.0, fail_at=0.03)
        s.step(0.01)
        s.fmu.reset()
        s.fmu.setupExperiment(startTime=0.0)
        s.t = 0.0
        s.init(u=2.0, fail_at=0.03)
        values = []
        for _ in range(3):
            s.step(0.01)
            values.append(s.get("y")[0])
        with pytest.raises(FMICallException) as failed:
            s.step(0.01)
        s.fmu.freeInstance()
        seen.append((values, str(failed.value), [m for m in s.messages if "worker pid" not in m]))
    assert seen[0] == seen[1] and seen[0][0] == pytest.approx([1.02, 1.04, 1.06])
    assert any("deliberate failure at t = 0.03" in m for m in seen[0][2])
