"""The command line's subcommands: one function per subcommand, given the parsed arguments, giving the exit status."""
from __future__ import annotations

import argparse
import os
import sys
from collections.abc import Callable
from pathlib import Path
from typing import TYPE_CHECKING, Any

from hsi_cosim.errors import InputError

if TYPE_CHECKING:
    from hsi_cosim.scenario.loader import Scenario
    from hsi_cosim.studies.run import RunResult


def output_folder(option: str, path: Path) -> Path:
    """Check, before anything runs, that the results can be written to the folder ``path``: a writable folder,
    in which every result file that exists already is a regular file (never a device, a FIFO or a socket)."""
    from hsi_cosim.studies.run import RESULT_FILES

    if path.exists() and not path.is_dir():
        raise InputError(option, str(path), "exists and is not a folder")
    for name in RESULT_FILES:
        target = path / name
        if target.exists() and not target.is_file():
            raise InputError(option, str(target), "exists and is not a regular file; results are written only "
                             "over regular files")
    existing = next((p for p in [path, *path.parents] if p.exists()), Path("."))
    if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK) or not _can_create_in(existing):
        raise InputError(option, str(path), f"cannot be created: {existing} is not a writable folder")
    return path


def _can_create_in(folder: Path) -> bool:
    """Whether a file can be made in ``folder`` (tried, then removed: root passes every access check, and
    /proc or a read-only mount still refuses)."""
    import tempfile

    try:
        fd, probe = tempfile.mkstemp(dir=folder, prefix=".hsi-cosim-probe-")
    except OSError:
        return False
    os.close(fd)
    os.unlink(probe)
    return True


def output_file(option: str, path: Path, suffix: str) -> Path:
    """Check, before anything runs, that the file ``path`` (ending in ``suffix``) can be written: absent or a
    regular file, in a writable folder."""
    if path.suffix.lower() != suffix:
        raise InputError(option, str(path), f"expected a file name ending in {suffix}")
    if path.exists() and not path.is_file():
        raise InputError(option, str(path), "exists and is not a regular file; results are written only over "
                         "regular files")
    try:
        output_folder(option, path.parent)
    except InputError as exc:
        raise InputError(option, str(path), exc.message) from None
    return path


def _checked(sc: Scenario) -> Scenario:
    """A scenario that also passed every FMU's initialization and the paper system's start checks."""
    from hsi_cosim import scenario
    from hsi_cosim.paper.couplings import coupling_warnings
    from hsi_cosim.paper.system import check_start

    scenario.check_initialization(sc)
    check_start(sc)
    for warning in coupling_warnings(sc):
        print(f"hsi-cosim: warning: {warning}", file=sys.stderr)
    return sc


def _run_overrides(args: argparse.Namespace) -> dict[str, Any]:
    return {"experiment.algorithm": args.algorithm, "experiment.step": args.step,
            "experiment.stop_time": args.stop_time, "fmi_version": args.fmi_version,
            "experiment.coupling": args.coupling}


def run(args: argparse.Namespace) -> int:
    from hsi_cosim import scenario
    from hsi_cosim.studies.run import simulate

    sc = _checked(scenario.load(args.scenario, _run_overrides(args), args.fmu_dir))
    out = output_folder("--out", Path(args.out) if args.out else Path("results") / sc.name)
    args.interruption.check()
    result = simulate(sc, progress=not args.quiet, storage=args.storage, interruption=args.interruption,
                      stop_if_link_lost=args.stop_if_link_lost, link_status=None if args.quiet else sys.stderr)
    return _finish(sc, result, out, args, "simulation")


def live(args: argparse.Namespace) -> int:
    from hsi_cosim import scenario
    from hsi_cosim.studies.live import lateness_figure, simulate_live, write_operator

    sc = _checked(scenario.load(args.scenario, _run_overrides(args), args.fmu_dir))
    out = output_folder("--out", Path(args.out) if args.out else Path("results") / f"{sc.name}_live")
    if args.mouse and not (args.view or args.view_snapshot):
        raise InputError("--mouse", "", "needs --view (the window the mouse drags in)")
    snapshot = output_file("--view-snapshot", Path(args.view_snapshot), ".png") if args.view_snapshot else None
    if args.view and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        print("hsi-cosim live: no display (DISPLAY is not set): the view draws nothing on screen; "
              "--view-snapshot PNG writes its last frame instead", file=sys.stderr)
    args.interruption.check()
    result, operator = simulate_live(sc, args.rtf, args.stop_if_late, None if args.quiet else sys.stderr, args.view,
                                     snapshot, args.mouse, args.interruption, args.stop_if_link_lost, args.storage)
    if operator is not None:
        write_operator(operator, out)
    if not args.no_plots:
        out.mkdir(parents=True, exist_ok=True)
        lateness_figure(result.summary["live"], out / "fig_lateness.png")
    return _finish(sc, result, out, args, "live run")


def device_emulator(args: argparse.Namespace) -> int:
    from components import device
    from hsi_cosim import scenario
    from hsi_cosim.studies.emulator import DeviceEmulator

    if args.ros:
        return _ros_device_emulator(args)
    if not 0 <= args.port <= 65535:
        raise InputError("--port", str(args.port), "a UDP port in 0..65535")
    try:
        key = device.load_key(args.key_file or "")
    except ValueError as exc:
        raise InputError("--key-file" if args.key_file else f"${device.KEY_VARIABLE}", "", str(exc)) from None
    sc = scenario.load(args.scenario, None, args.fmu_dir)
    try:
        emulator = DeviceEmulator(sc, args.port, args.loss, args.reorder, args.seed, args.host, key, args.u_max,
                                  args.link_timeout)
    except OSError as exc:
        raise InputError("--port", str(args.port), f"cannot listen there: {exc}") from None
    auth = "authenticated" if key else "unauthenticated (no device key: loopback only)"
    print(f"hsi-cosim device-emulator: the master arm of {sc.source} on udp://{args.host}:{emulator.port}, {auth}",
          flush=True)

    def summary() -> str:
        refused = ", ".join(f"{n} {r}" for r, n in emulator.refused.items() if n) or "none"
        return (f"{emulator.runs} runs, {emulator.steps} steps, {emulator.dropped} replies dropped, "
                f"{emulator.held_back} reordered, {emulator.saturated} torques saturated, {emulator.outages} outages; "
                f"refused: {refused}")

    return _serve(emulator, "device-emulator", summary, args)


def _serve(server: Any, name: str, summary: Callable[[], str], args: argparse.Namespace) -> int:
    """Serve until stopped (Ctrl-C, SIGTERM), close, print ``summary()``; the exit status."""
    try:
        server.serve(lambda: args.interruption.requested)
    finally:
        server.close()
    print(f"hsi-cosim {name}: {summary()}", flush=True)
    return args.interruption.exit_status if args.interruption.requested else 0


def _ros_device_emulator(args: argparse.Namespace) -> int:
    from hsi_cosim import scenario
    from hsi_cosim.studies.ros_device import RosDeviceEmulator

    sc = scenario.load(args.scenario, None, args.fmu_dir)
    try:
        emulator = RosDeviceEmulator(sc, args.driver, args.joint_states, args.force_topic, args.domain_id, args.rate,
                                     args.u_max, args.link_timeout,
                                     lambda s: print(f"hsi-cosim device-emulator: {s}", file=sys.stderr, flush=True))
    except ImportError as exc:
        raise InputError("--ros", "", f"needs the Python package cyclonedds (pip install 'hsi-cosim[ros]'): "
                         f"{exc}") from None
    print(f"hsi-cosim device-emulator: the master arm of {sc.source} as a {args.driver} driver on DDS domain "
          f"{args.domain_id} ({emulator.link.config}): {args.joint_states} at {args.rate:g} Hz, force on "
          f"{args.force_topic}", flush=True)
    return _serve(emulator, "device-emulator", lambda: f"{emulator.runs} runs, {emulator.steps} steps, "
                  f"{emulator.saturated} torques saturated, {emulator.invalid} invalid forces, {emulator.outages} "
                  "outages", args)


def ros_swarm(args: argparse.Namespace) -> int:
    from hsi_cosim import scenario
    from hsi_cosim.studies.ros_swarm import SwarmSimulator

    sc = scenario.load(args.scenario, None, args.fmu_dir)
    try:
        sim = SwarmSimulator(sc, args.instance, args.rate, args.link_timeout,
                             lambda s: print(f"hsi-cosim ros-swarm: {s}", file=sys.stderr, flush=True))
    except ImportError as exc:
        raise InputError("ros-swarm", "", f"needs the Python package cyclonedds (pip install 'hsi-cosim[ros]'): "
                         f"{exc}") from None
    mode = "lockstep on /clock" if sim.lockstep else f"free running at {sim.rate:g} Hz"
    print(f"hsi-cosim ros-swarm: {sim.n} robots of {sc.source} ({sim.instance}) on DDS domain {sim.domain_id}, "
          f"{sim.link.config}, {mode}", flush=True)
    return _serve(sim, "ros-swarm", lambda: f"{sim.runs} runs, {sim.steps} steps, {sim.late} late, {sim.invalid} "
                  f"invalid commands, {sim.outages} outages", args)


def _finish(sc: Scenario, result: RunResult, out: Path, args: argparse.Namespace, what: str) -> int:
    """Write a run's files, print its summary, and give the exit status."""
    from hsi_cosim.studies.run import write_outputs

    files = write_outputs(sc, result, out, plots=not args.no_plots)
    if not args.quiet:
        _print_summary(result.summary, files)
    info = result.info
    if info.error:
        print(f"hsi-cosim: {what} failed: {info.error}; partial results in {out}", file=sys.stderr)
        return 1
    if info.interrupted:
        print(f"hsi-cosim: {what} interrupted by {info.interrupted} at t = {info.time:.6g} s; partial results "
              f"in {out}", file=sys.stderr)
        return args.interruption.exit_status
    return 0


def _print_summary(s: dict, files: list[Path]) -> None:
    from hsi_cosim.studies.run import summary_table

    rows = summary_table(s)
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"{k:<{width}}  {v}")
    print("wrote " + ", ".join(str(f) for f in files))


def reference(args: argparse.Namespace) -> int:
    from hsi_cosim import scenario
    from hsi_cosim.studies.run import reference

    sc = _checked(scenario.load(args.scenario, {"experiment.stop_time": args.stop_time}, args.fmu_dir))
    out = output_folder("--out", Path(args.out) if args.out else Path("results") / f"{sc.name}_reference")
    args.interruption.check()
    return _finish(sc, reference(sc, args.step, args.interruption, progress=not args.quiet), out, args, "reference")


def linearize(args: argparse.Namespace) -> int:
    from hsi_cosim import scenario
    from hsi_cosim.studies import linearized

    sc = _checked(scenario.load(args.scenario, {"experiment.stop_time": args.stop_time}, args.fmu_dir))
    out = output_folder("--out", Path(args.out) if args.out else Path("results") / f"{sc.name}_linear")
    rows, summary = linearized.study(sc, args.delays, args.pade, args.step, progress=True)
    files = linearized.write(rows, summary, out)
    print(f"{len(rows)} cases at t = {', '.join(f'{t:g}' for t in summary['segment_ends_s'])} s: largest Re of "
          f"the modes the delays move {summary['max_real_delayed']:.3g} 1/s ({summary['unstable_cases']} cases "
          f"unstable); spectral abscissa per segment end "
          f"{', '.join(f'{v:.3g}' for v in summary['max_real'].values())} 1/s, the same for every delay to "
          f"{summary['max_real_spread']:.1g}")
    for t, p in summary["points"].items():
        print(f"  t = {t} s: {p['nearest_surface']} {p['margin']:.2g} apart (a switching surface of (24)); "
              f"finite-difference step {p['fd_step']:.2g}; a 10x smaller one moved the spectral abscissa by "
              f"{p['fd_sensitivity']:.2g} and any eigenvalue by {p['fd_eigenvalue_change']:.2g}")
    print("wrote " + ", ".join(map(str, files)))
    return 0


def convergence(args: argparse.Namespace) -> int:
    from hsi_cosim import scenario
    from hsi_cosim.studies import convergence

    steps = args.steps
    stop = {"experiment.stop_time": args.stop_time}
    base = scenario.load(args.scenario, stop, args.fmu_dir)  # bad input fails here, first
    interval = convergence.common_interval([*steps, args.reference_step], base.experiment.interval)

    def load(h: float, coupling: str) -> scenario.Scenario:
        overrides = {**stop, "experiment.step": h, "experiment.output_interval": interval,
                     "experiment.coupling": coupling}
        return scenario.load(args.scenario, overrides, args.fmu_dir)

    for h in steps:
        load(h, args.coupling[0])  # every step must give a valid scenario, before anything runs
    out = output_folder("--out", Path(args.out) if args.out else Path("results") / "convergence")
    rows, _ = convergence.study(load, steps, args.reference_step, args.interruption, args.coupling)
    if args.interruption.requested:
        print(f"hsi-cosim: convergence study interrupted by {args.interruption.name}; nothing written",
              file=sys.stderr)
        return args.interruption.exit_status
    files = convergence.write(rows, out)
    print(convergence.table(rows))
    for coupling in args.coupling:
        best = convergence.largest_accurate_step(rows, coupling)
        print(f"{coupling}: largest step with max error below 0.5 % of every signal's range: {best or 'none'}")
    print("wrote " + ", ".join(map(str, files)))
    return 0


def sweep(args: argparse.Namespace) -> int:
    from hsi_cosim.studies.sweep import run_sweep, security

    tls = {"ca_file": args.tls_ca_file, "cert": args.tls_cert, "key": args.tls_key}
    try:
        security(args.scheduler, tls)
    except ValueError as exc:
        raise InputError("--scheduler", args.scheduler or "", str(exc)) from None
    out = output_folder("--out", Path(args.out) if args.out else Path("results") / Path(args.sweep).stem)
    rows, meta = run_sweep(Path(args.sweep), out, args.scheduler, args.workers, args.fmu_dir, not args.quiet, tls,
                           args.interruption, args.fresh, args.coupling)
    reused = f" ({meta['reused']} stored results reused)" if meta["reused"] else ""
    print(f"{meta['finished']} of {meta['cases']} cases on {meta['workers']} workers in {meta['wall_time_s']:.1f} s"
          f"{reused}: {meta['settled']} settled, {meta['failed']} failed; wrote {out}")
    if meta["interrupted"]:
        print(f"hsi-cosim: sweep interrupted by {meta['interrupt_signal']}: {meta['finished']} of {meta['cases']} "
              f"cases finished and written; run it again to finish the rest", file=sys.stderr)
        return args.interruption.exit_status
    if meta["failed"] == meta["cases"]:
        print(f"hsi-cosim: every case of the sweep failed ({meta['failed']} of {meta['cases']}); see "
              f"{out / 'sweep.csv'}", file=sys.stderr)
        return 1
    return 0


def export(args: argparse.Namespace) -> int:
    from hsi_cosim import scenario
    from hsi_cosim.scenario import ssp_write

    ecco = args.algorithm == "ecco"  # libcosim's algorithm, on the FMUs and connections of a Jacobi scenario
    sc = scenario.load(args.scenario, {"experiment.algorithm": "jacobi" if ecco else args.algorithm}, args.fmu_dir)
    target = ssp_write.export(sc, Path(args.output), args.format, ecco)
    print(f"wrote {target} ({args.format}: {len(sc.instances)} FMUs, {len(sc.connections)} connections, "
          f"step {sc.experiment.step:g} s)")
    return 0


def validate(args: argparse.Namespace) -> int:
    from hsi_cosim import scenario

    sc = _checked(scenario.load(args.scenario, None, args.fmu_dir))
    print(f"{args.scenario}: valid ({len(sc.instances)} instances, {len(sc.connections)} scalar connections, "
          f"{sc.experiment.steps} steps of {sc.experiment.step:g} s)")
    return 0


def build(args: argparse.Namespace) -> int:
    from fmu_build import build_all

    out = Path(args.out or args.fmu_dir)
    if args.out:
        output_folder("--out", out)
    if args.prune:
        if args.scenario:
            raise InputError("--prune", "", "prunes the whole FMU folder; give no scenario with it")
        from fmu_build.cache import prune

        print(prune(out).report(out))
        return 0
    if args.scenario:
        from hsi_cosim import scenario

        overrides = {} if args.fmi_version is None else {"fmi_version": args.fmi_version}
        sc = scenario.load(args.scenario, overrides, out)
        paths = sorted({s.path for s in sc.instances})
    else:
        paths = [str(p) for p in build_all(out, fmi_version=args.fmi_version or 2)]
    for p in paths:
        print(p)
    return 0


def info(args: argparse.Namespace) -> int:
    from fmu_build import FMU_TYPES
    from hsi_cosim.info import describe

    tables = [describe(fmu, args.fmu_dir, markdown=args.markdown) for fmu in args.fmu or FMU_TYPES]
    print("\n\n".join(tables))
    return 0
