"""The FMUs in native hosts: C programs with no Python in them, run in a clean environment (docs/fmus.md).

The hosts (tests/native) are compiled here with the system C compiler. A clean environment is ``env -i`` with
PATH and HOME only: no LD_PRELOAD, no PYTHONPATH, no virtual environment on PATH; each FMU's loader finds the
Python environment it was built from.
"""
from __future__ import annotations

import os
import re
import shutil
import subprocess
import sys
import sysconfig
import zipfile
from pathlib import Path

import numpy as np
import pytest
from native_hosts import (
    CLEAN,
    OTHER,
    OWN,
    PAPER_SIGNALS,
    STEPS,
    Case,
    H,
    delay_line,
    libcosim_paper,
    other_libpython,
    rows,
    run_host,
)

from fmu_build import FMU_TYPES, build_all, build_fmu, native
from helpers import PAPER
from hsi_cosim.engine.fmu import open_instance
from hsi_cosim.studies.run import simulate


def test_every_type_runs_twice_in_one_native_process(hosts, cases):
    """Instantiate, initialize, step, read, free, instantiate again: every type one after another, then exit."""
    assert len(cases) == len(FMU_TYPES)
    done = run_host(hosts[2 if not cases[0].fmi3 else 3], ["--runs", "2", *sum((c.args() for c in cases), [])])
    assert done.returncode == 0, done.stderr[-3000:]
    got = rows(done.stdout)
    for case in cases:
        expected = case.reference()
        for run in (0, 1):
            assert np.array_equal(got[case.id, run], expected), (case.id, run)


def test_every_type_at_once_from_threads_of_a_native_process(hosts, cases):
    """Each FMU in a thread of its own, all stepping at once (libcosim steps its slaves so)."""
    done = run_host(hosts[3 if cases[0].fmi3 else 2], ["--threads", *sum((c.args() for c in cases), [])])
    assert done.returncode == 0, done.stderr[-3000:]
    got = rows(done.stdout)
    for case in cases:
        assert np.array_equal(got[case.id, 0], case.reference()), case.id


def test_each_instance_says_which_path_serves_it_once_where_logging_is_on(hosts, cases):
    """One line at instantiation (logAll, status OK): direct access, or pythonfmu's path and why; none with
    logging off."""
    case = next(c for c in cases if c.id == "DelayLine")
    host = hosts[3 if case.fmi3 else 2]
    for env, expected in ((CLEAN, "direct access: getReal/setReal of vector elements"),
                          ({**CLEAN, "HSI_COSIM_DIRECT": "0"}, "pythonfmu's path: HSI_COSIM_DIRECT=0")):
        done = run_host(host, ["--runs", "2", *case.args()], env=env)
        assert done.returncode == 0, done.stderr[-2000:]
        said = [line for line in done.stderr.splitlines() if "path" in line or "direct access" in line]
        assert len(said) == 2 and all(line.startswith(f"[{case.id}] status 0 logAll: {expected}") for line in said), \
            done.stderr[-2000:]
    quiet = run_host(host, ["--quiet", *case.args()])
    assert quiet.returncode == 0 and "direct access" not in quiet.stderr


def test_a_host_that_forks_while_its_threads_step_leaves_a_child_that_runs_the_fmus(hosts, cases):
    """A multithreaded native host forks five times while two threads are inside FMUs (one of them holds the
    GIL at almost any moment): each child, with one thread, instantiates, steps and frees an FMU and exits 0
    (by exit or _exit) with the values of ten steps. Before the loader's fork handlers the child's first call
    waited forever for a GIL held by a thread it does not have (a hang in most runs of five forks)."""
    first, second = (next(c for c in cases if c.id == ident) for ident in ("SwarmController", "HumanOperator"))
    args = [*first.args(), *second.args()]
    args[3] = args[9] = "20000"  # the threads step for about a second; the children step STEPS times
    done = run_host(hosts[3 if first.fmi3 else 2], ["--threads", "--fork", str(STEPS), *args])
    assert done.returncode == 0, done.stderr[-3000:]
    children = [np.array([float(v) for v in line.split()[2:]]) for line in done.stdout.splitlines()
                if line.startswith("SwarmController -1 ")]
    expected = first.reference()
    assert len(children) == 5 and all(np.array_equal(v, expected) for v in children)


def test_a_native_host_reads_the_output_derivatives_the_master_reads(hosts, test_fmus, tmp_path):
    """fmi2GetRealOutputDerivatives in a C host (served by the loader, no Python in the host): the switched
    ramp's y = 1 + 0.5 t and dy/dt = 0.5 after ten steps, as our master reads them through FMPy."""
    case = Case(test_fmus["hsi_test_step_source"], tmp_path)
    done = run_host(hosts[2], ["--rates", *case.args()])
    assert done.returncode == 0, done.stderr[-3000:]
    expected = case.reference(rates=True)
    assert np.array_equal(rows(done.stdout)[case.id, 0], expected)
    assert np.allclose(expected, [1.0 + 0.5 * STEPS * H, 0.5], rtol=1e-14)


def test_the_loader_exports_what_pythonfmus_library_does(cases):
    nm = shutil.which("nm")
    assert nm, "nm (binutils) comes with the C compiler"
    case = cases[0]
    folder = case.dir / "binaries" / ("x86_64-linux" if case.fmi3 else "linux64")

    def exported(lib: Path) -> set[str]:
        listing = subprocess.run([nm, "-D", "--defined-only", str(lib)], capture_output=True, text=True).stdout
        return {line.split()[-1] for line in listing.splitlines() if re.search(r" T fmi[23]", line)}

    ours, theirs = exported(folder / f"{case.id}.so"), exported(folder / f"{case.id}{native.PYTHONFMU_SUFFIX}")
    assert ours == theirs and len(ours) == (75 if case.fmi3 else 34)
    undefined = subprocess.run([nm, "-D", "--undefined-only", str(folder / f"{case.id}.so")], capture_output=True,
                               text=True).stdout
    assert "Py" not in undefined  # a native host's dlopen needs no Python


def test_without_a_compiler_the_build_says_so_and_keeps_pythonfmus_binary(tmp_path, monkeypatch):
    monkeypatch.setattr(native, "compiler", lambda: None)
    native.loader_binary.cache_clear()
    try:
        with pytest.warns(RuntimeWarning, match="no C compiler.*Python hosts only"):
            path = build_fmu("DelayLine", tmp_path)
    finally:
        native.loader_binary.cache_clear()
    names = zipfile.ZipFile(path).namelist()
    assert "binaries/linux64/DelayLine.so" in names and native.ENVIRONMENT_FILE not in names
    assert not any(n.endswith(native.PYTHONFMU_SUFFIX) for n in names)


# ---- the error path: no usable Python, one line in the host's log, the host goes on ---------------------------

def refused(host: Path, case: Case, env: dict[str, str]) -> str:
    """Run the host on a case that cannot start: exit 0, no values, and the one line the FMU logged."""
    done = run_host(host, ["--runs", "2", *case.args()], env=env)
    assert done.returncode == 0 and done.stdout == "", done.stderr
    logged = [line for line in done.stderr.splitlines() if line.startswith("[DelayLine] status 3 logError:")]
    assert len(logged) == 2 and "fmi2Instantiate returned NULL" in done.stderr  # one line per instantiation
    assert len(logged[0]) < 400
    return logged[0]


def test_an_environment_that_is_gone_fails_instantiate_with_one_line(hosts, fmu_dir, tmp_path):
    case = delay_line(fmu_dir, tmp_path)
    record = case.dir / native.ENVIRONMENT_FILE
    record.write_text(re.sub(r"executable=.*", "executable=/nowhere/bin/python", record.read_text()))
    line = refused(hosts[2], case, CLEAN)
    assert "/nowhere/bin/python" in line and "is gone" in line and "HSI_COSIM_PYTHON" in line


def test_unreadable_resources_fail_instantiate_with_one_line(hosts, fmu_dir, tmp_path):
    case = delay_line(fmu_dir, tmp_path)
    (case.dir / native.ENVIRONMENT_FILE).unlink()
    assert "python_environment.txt" in refused(hosts[2], case, CLEAN)


def test_a_missing_model_script_is_refused_with_one_line_not_a_crash(hosts, fmu_dir, tmp_path):
    """pythonfmu's findClass dies on a resources folder without the model's script (SIGSEGV, host and all); the
    loader looks for it first, with logging on or off."""
    case = delay_line(fmu_dir, tmp_path)
    module = (case.dir / "resources" / "slavemodule.txt").read_text().strip()
    (case.dir / "resources" / f"{module}.py").unlink()
    assert f"resources/{module}.py is missing (the model's script)" in refused(hosts[2], case, CLEAN)
    done = run_host(hosts[2], ["--quiet", *case.args()])
    assert done.returncode == 0 and "is missing (the model's script)" in done.stderr, done.stderr


@pytest.mark.parametrize("version", [2, 3])
def test_a_model_that_cannot_be_made_is_named_in_one_line_with_logging_off(hosts, fmu_dir, tmp_path, version):
    """pythonfmu (FMI 2.0) says why an instantiation failed only with loggingOn true; FMI has errors reported
    whatever it says, so the loader asks again with it on and passes the reason on in one line. pythonfmu3 (FMI
    3.0) reports it itself."""
    case = Case(build_fmu("DelayLine", fmu_dir, fmi_version=version), tmp_path)
    module = (case.dir / "resources" / "slavemodule.txt").read_text().strip()
    script = case.dir / "resources" / f"{module}.py"
    with open(script, "a") as f:  # the model's constructor fails (a model module that raises crashes pythonfmu3)
        f.write("\ndef _broken(self, **kwargs):\n    raise RuntimeError('a broken model')\n\n\n"
                "DelayLine.__init__ = _broken\n")
    done = run_host(hosts[version], ["--quiet", *case.args()])
    assert done.returncode == 0 and done.stdout == "", done.stderr
    logged = [line for line in done.stderr.splitlines() if "status 3" in line or "status 4" in line]
    assert len(logged) == 1 and "a broken model" in " ".join(done.stderr.splitlines()), done.stderr
    if version == 2:
        assert "status 3 logError: " in logged[0] and "RuntimeError('a broken model')" in logged[0]


@pytest.mark.parametrize("version", [2, 3])
@pytest.mark.parametrize("tail, error", [("raise RuntimeError('a script that raises')", "RuntimeError"),
                                         ("def (:", "SyntaxError")], ids=["raises", "syntax"])
def test_a_model_script_that_does_not_import_is_refused_in_one_line(hosts, fmu_dir, tmp_path, version, tail, error):
    """A model script that raises on import, or does not parse: pythonfmu3 0.3.4 crashed the host (SIGSEGV), so
    the FMI 3.0 loader imports it first; pythonfmu (FMI 2.0) reports it itself. Either way one line per
    instantiation with logging off or on, and the host goes on."""
    case = Case(build_fmu("DelayLine", fmu_dir, fmi_version=version), tmp_path)
    module = (case.dir / "resources" / "slavemodule.txt").read_text().strip()
    script = case.dir / "resources" / f"{module}.py"
    script.write_text(f"{script.read_text()}\n{tail}\n")
    for logging in ([], ["--quiet"]) if version == 3 else (["--quiet"],):
        done = run_host(hosts[version], ["--runs", "2", *logging, *case.args()])
        assert done.returncode == 0 and done.stdout == "", done.stderr[-2000:]
        logged = [line for line in done.stderr.splitlines() if line.startswith("[DelayLine] status 3 logError:")]
        assert len(logged) == 2 and error in logged[0], done.stderr[-2000:]


def test_hsi_cosim_python_naming_another_version_or_nothing_is_refused(hosts, fmu_dir, tmp_path):
    case = delay_line(fmu_dir, tmp_path)
    other = tmp_path / "py312"
    (other / "lib" / "python3.12").mkdir(parents=True)
    line = refused(hosts[2], case, {**CLEAN, "HSI_COSIM_PYTHON": str(other)})
    assert f"HSI_COSIM_PYTHON={other} holds Python 3.12" in line and f"{sys.version_info[1]}" in line
    line = refused(hosts[2], case, {**CLEAN, "HSI_COSIM_PYTHON": str(tmp_path / "missing")})
    assert "holds no Python" in line


def test_an_environment_without_numpy_is_named(hosts, fmu_dir, tmp_path):
    bare = tmp_path / "bare"
    subprocess.run([sys.executable, "-m", "venv", "--without-pip", str(bare)], check=True)
    case = delay_line(fmu_dir, tmp_path)
    line = refused(hosts[2], case, {**CLEAN, "HSI_COSIM_PYTHON": str(bare)})
    assert "cannot import numpy" in line and "No module named 'numpy'" in line


def test_hsi_cosim_python_points_a_moved_fmu_at_an_environment(hosts, fmu_dir, tmp_path):
    """The recorded environment gone, HSI_COSIM_PYTHON names this one (a venv): the FMU runs."""
    case = delay_line(fmu_dir, tmp_path)
    record = case.dir / native.ENVIRONMENT_FILE
    record.write_text(re.sub(r"(executable|site)=.*", r"\1=/nowhere", record.read_text()))
    done = run_host(hosts[2], case.args(), env={**CLEAN, "HSI_COSIM_PYTHON": sys.prefix})
    assert done.returncode == 0, done.stderr
    assert np.array_equal(rows(done.stdout)["DelayLine", 0], case.reference())


# ---- the exit crash ---------------------------------------------------------------------------------------------

def test_exit_reads_no_freed_memory(hosts, fmu_dir, tmp_path):
    """pythonfmu's library alone (Python preloaded by hand, as the only way before) reads freed memory at exit in
    finalizePythonInterpreter, which aborted 7 of 8 types; through the loader, valgrind finds no such read."""
    valgrind = shutil.which("valgrind")
    assert valgrind, "the exit test needs valgrind (.ci/run installs it)"
    case = delay_line(fmu_dir, tmp_path)
    command = [valgrind, "--error-limit=no", "--num-callers=20"]
    env = {**CLEAN, "HSI_COSIM_KERNELS": "numpy"}
    through_loader = run_host(hosts[2], ["--runs", "2", *case.args()], env=env, prefix=command)
    assert through_loader.returncode == 0, through_loader.stderr[-3000:]
    assert "finalizePythonInterpreter" not in through_loader.stderr
    assert not re.search(r"Invalid (write|free)", through_loader.stderr)

    bare = tmp_path / "pythonfmu_only"
    shutil.copytree(case.dir, bare)
    lib = bare / "binaries" / "linux64"
    os.replace(lib / f"DelayLine{native.PYTHONFMU_SUFFIX}", lib / "DelayLine.so")
    preloaded = {**env, "LD_PRELOAD": native.libpython(), "PYTHONHOME": sys.base_prefix,
                 "PYTHONPATH": sysconfig.get_paths()["purelib"]}
    alone = run_host(hosts[2], [str(bare), *case.args()[1:]], env=preloaded, prefix=command)
    assert re.search(r"Invalid read[^\n]*\n(==\d+==\s+at[^\n]*\n)?[^\n]*finalizePythonInterpreter", alone.stderr), \
        alone.stderr[-3000:]


def test_fmi2_scripts_keep_the_reference_pythonfmu_releases(fmu_dir):
    """pythonfmu 0.7.0 releases a reference to the script module's globals at every instantiation that it never
    took (fmu_build appends keep_globals): after several instances the dict still has a reference per referrer."""
    import gc

    case_path = build_all(fmu_dir)[FMU_TYPES.index("DelayLine")]
    instances = [open_instance(f"d{k}", str(case_path)) for k in range(4)]
    for inst in instances:
        inst.instantiate(0.0, None)
    module = next(m for name, m in sys.modules.items() if name.startswith("hsi_delay_line_"))
    namespace = vars(module)
    assert sys.getrefcount(namespace) - 1 >= len(gc.get_referrers(namespace))
    for inst in instances:
        inst.close()


# ---- libcosim's C API -------------------------------------------------------------------------------------------

def test_libcosim_c_api_runs_the_paper_osp_export_and_agrees(fmu_dir, tmp_path):
    """A C program on libcosimc (from the libcosimpy wheel) runs the paper's OSP export for 20 s, in a clean
    environment, and reads X_l and X_r with full double precision (last-value observer)."""
    stop, step = 20.0, 0.005
    host, sc, args = libcosim_paper(fmu_dir, tmp_path, PAPER, stop, step)
    done = run_host(host, args)
    assert done.returncode == 0, done.stderr[-3000:]
    theirs = np.array([[float(v) for v in line.split()] for line in done.stdout.splitlines()])

    result = simulate(sc)
    ours = result.values[:, [result.columns.index(f"{i}.{v}") for i, v in PAPER_SIGNALS]]
    assert theirs.shape == (round(stop / step), 6)
    # Both are Jacobi: libcosim's row k is after step k + 1, ours[k + 1].
    print(f"libcosim's C API against our Jacobi run over {stop:g} s: {np.max(np.abs(theirs - ours[1:])):.3g}")
    assert np.max(np.abs(theirs - ours[1:])) < 1e-9


# ---- a host with a Python of its own: never crashed into ----------------------------------------------------

@pytest.mark.parametrize("version,mode", [(OWN, "local"), (OTHER, "local"), (OTHER, "local-started")])
def test_a_host_with_its_own_local_python_runs_the_fmu_on_the_fmus_own(hosts, fmu_dir, tmp_path, version, mode):
    """A libpython the host loaded RTLD_LOCAL (started or not, of the FMU's version or another) stays the
    host's: the FMU starts its own beside it, and answers as in our master (it crashed: SIGSEGV)."""
    lib = other_libpython(version)
    if lib is None:
        pytest.skip(f"no other libpython{version} on this machine")
    case = delay_line(fmu_dir, tmp_path)
    done = run_host(hosts[2], ["--preload", str(lib), mode, "--runs", "2", *case.args()])
    assert done.returncode == 0, done.stderr[-3000:]
    got = rows(done.stdout)
    assert np.array_equal(got[case.id, 0], case.reference()) and np.array_equal(got[case.id, 1], case.reference())


@pytest.mark.parametrize("version,mode,message", [
    (OWN, "global", "in its global symbol scope, not started"),
    (OTHER, "global", "in its global symbol scope, not started"),
    (OTHER, "global-started", f"the host runs Python {OTHER}."),
    (OWN, "global-started", "has pythonfmu none"),
])
def test_a_host_with_a_python_in_its_global_scope_runs_the_fmu_out_of_process(hosts, fmu_dir, tmp_path, version,
                                                                              mode, message):
    """A libpython in the global scope is what pythonfmu's library binds to: not started, of another version, or
    started on an environment without the FMU's pythonfmu, it cannot run the FMU in process, so the FMU runs in a
    worker of its own Python (and says why once, where logging is on), answering as in our master; with
    HSI_COSIM_OUT_OF_PROCESS=0 it refuses to instantiate with one line naming the host's Python (or what it
    lacks), and the host goes on."""
    lib = other_libpython(version)
    if lib is None:
        pytest.skip(f"no other libpython{version} on this machine")
    case = delay_line(fmu_dir, tmp_path)
    args = ["--preload", str(lib), mode, "--runs", "2", *case.args()]
    done = run_host(hosts[2], args)
    assert done.returncode == 0, done.stderr[-3000:]
    got = rows(done.stdout)
    assert np.array_equal(got[case.id, 0], case.reference()) and np.array_equal(got[case.id, 1], case.reference())
    said = [line for line in done.stderr.splitlines() if "out of process: worker pid" in line]
    assert len(said) == 2 and message in said[0] and str(lib) in said[0], done.stderr[-2000:]
    done = run_host(hosts[2], args, env={**CLEAN, "HSI_COSIM_OUT_OF_PROCESS": "0"})
    assert done.returncode == 0 and done.stdout == "", done.stderr[-3000:]
    logged = [line for line in done.stderr.splitlines() if line.startswith("[DelayLine] status 3 logError:")]
    assert len(logged) == 2 and message in logged[0] and str(lib) in logged[0], done.stderr[-2000:]


def test_instance_after_instance_the_resident_set_stays_bounded(hosts, fmu_dir, tmp_path):
    """2,000 instantiate/free cycles of an FMI 2.0 DelayLine in a native host, after 100 to warm up, grow its
    resident set by less than 1 MB. pythonfmu 0.7.0 made a new model class at every fmi2Instantiate and kept it
    (16.4 kB a cycle); the FMU's entry script now binds a stand-in there (fmu_build/build.py), of which findClass
    keeps a list of two and one bytes (868 kB over the 2,000 cycles, then 143 B a cycle: docs/fmus.md)."""
    case = delay_line(fmu_dir, tmp_path)
    args = case.args()
    args[3] = "1"  # one step a cycle
    done = run_host(hosts[2], ["--runs", "2100", "--rss", *args])
    assert done.returncode == 0, done.stderr[-3000:]
    ident, _, before, after, cycles = next(line for line in done.stdout.splitlines() if " rss " in line).split()
    growth_kb = int(after) - int(before)
    assert int(cycles) == 2000
    assert growth_kb < 1024, f"{growth_kb} kB over 2,000 cycles"  # 2.4 MB with the stand-in before, 32.8 MB first
