"""The hsi-cosim command line.

Exit status: 0 on success; 2 for bad input (one line on stderr naming the file
or option and what was expected, nothing written); 1 for a simulation that
failed (the message names the instance, the time and the cause; the partial
results are written); 128 + the signal number for a run interrupted by SIGINT
(130) or SIGTERM (143), whose results up to that point are written.
"""
from __future__ import annotations

import argparse
import atexit
import math
import os
import sys
from pathlib import Path
from typing import TYPE_CHECKING

from components.device import DEFAULT_PORT
from hsi_cosim.engine.interrupt import Interrupted, signals_caught
from hsi_cosim.errors import InputError

if TYPE_CHECKING:
    from hsi_cosim.scenario.loader import Scenario
    from hsi_cosim.studies.run import RunResult


def _output_folder(option: str, path: Path) -> Path:
    """Check, before anything runs, that the results can be written to the folder ``path``."""
    if path.exists() and not path.is_dir():
        raise InputError(option, str(path), "exists and is not a folder")
    existing = next((p for p in [path, *path.parents] if p.exists()), Path("."))
    if not existing.is_dir() or not os.access(existing, os.W_OK | os.X_OK):
        raise InputError(option, str(path), f"cannot be created: {existing} is not a writable folder")
    return path


def _checked(sc: Scenario) -> Scenario:
    """A scenario that also passed every FMU's initialization and the paper system's start checks."""
    from hsi_cosim import scenario
    from hsi_cosim.paper.system import check_start

    scenario.check_initialization(sc)
    check_start(sc)
    return sc


def _run(args: argparse.Namespace) -> int:
    from hsi_cosim import scenario
    from hsi_cosim.studies.run import simulate

    overrides = {"experiment.algorithm": args.algorithm, "experiment.step": args.step,
                 "experiment.stop_time": args.stop_time, "fmi_version": args.fmi_version}
    sc = _checked(scenario.load(args.scenario, overrides, args.fmu_dir))
    out = _output_folder("--out", Path(args.out) if args.out else Path("results") / sc.name)
    args.interruption.check()
    result = simulate(sc, progress=not args.quiet, storage=args.storage, interruption=args.interruption,
                      stop_if_link_lost=args.stop_if_link_lost, link_status=None if args.quiet else sys.stderr)
    return _finish(sc, result, out, args, "simulation")


def _live(args: argparse.Namespace) -> int:
    from hsi_cosim import scenario
    from hsi_cosim.studies.live import simulate_live, write_operator

    sc = _checked(scenario.load(args.scenario, {"experiment.stop_time": args.stop_time}, args.fmu_dir))
    out = _output_folder("--out", Path(args.out) if args.out else Path("results") / f"{sc.name}_live")
    if args.mouse and not (args.view or args.view_snapshot):
        raise InputError("--mouse", "", "needs --view (the window the mouse drags in)")
    if args.view and sys.platform.startswith("linux") and not os.environ.get("DISPLAY"):
        print("hsi-cosim live: no display (DISPLAY is not set): the view draws nothing on screen; "
              "--view-snapshot PNG writes its last frame instead", file=sys.stderr)
    args.interruption.check()
    result, operator = simulate_live(sc, args.rtf, args.stop_if_late, None if args.quiet else sys.stderr, args.view,
                                     Path(args.view_snapshot) if args.view_snapshot else None, args.mouse,
                                     args.interruption, args.stop_if_link_lost)
    if operator is not None:
        write_operator(operator, out)
    return _finish(sc, result, out, args, "live run")


def _device_emulator(args: argparse.Namespace) -> int:
    from components import device
    from hsi_cosim import scenario
    from hsi_cosim.studies.emulator import DeviceEmulator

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
    try:
        emulator.serve(lambda: args.interruption.requested)
    finally:
        emulator.close()
    refused = ", ".join(f"{n} {r}" for r, n in emulator.refused.items() if n) or "none"
    print(f"hsi-cosim device-emulator: {emulator.runs} runs, {emulator.steps} steps, {emulator.dropped} replies "
          f"dropped, {emulator.held_back} reordered, {emulator.saturated} torques saturated, {emulator.outages} "
          f"outages; refused: {refused}", flush=True)
    return args.interruption.exit_status if args.interruption.requested else 0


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
    rows = [("scenario", s["scenario"]), ("algorithm", s["algorithm"]),
            ("step [s]", f"{s['communication_step_s'] or s.get('reference_step_s'):g}"), ("steps", s["steps"]),
            ("wall time [s]", f"{s['wall_time_s']:.2f}"),
            ("real-time factor", f"{s['real_time_factor']:.2f}" if s["real_time_factor"] else "-"),
            ("partial", s["partial"])]
    if "tracking_error_final" in s:
        rows.append(("alpha X_l - X_r at stop", ", ".join(f"{e:+.4f}" for e in s["tracking_error_final"])))
        for t, e in s["tracking_error_at"].items():
            rows.append((f"  at t = {t} s", ", ".join(f"{x:+.4f}" for x in e)))
        for o in s["min_obstacle_distance"]:
            rows.append((f"min dist to obstacle {o['centre']}", f"{o['min_distance']:.3f} "
                         f"(r_o = {o['r_o']:g}, R_o = {o['R_o']:g})"))
        rows.append(("min inter-robot distance",
                     f"{s['min_inter_robot_distance']:.3f} (r = {s['collision_radius']:g})"))
        for name, ok in s.get("paper_checks", {}).items():
            rows.append((f"check {name}", "pass" if ok else "FAIL"))
    if "live" in s:
        lv = s["live"]
        rows.append(("live: real-time factor", f"{lv['achieved_real_time_factor'] or 0:.4f} (target "
                                               f"{lv['target_real_time_factor']:g})"))
        rows.append(("live: deadline misses", f"{lv['deadline_misses']} of {lv['points']}; lateness max "
                                              f"{1e3 * lv['max_lateness_s']:.2f} ms, 99th percentile "
                                              f"{1e3 * lv['p99_lateness_s']:.2f} ms"))
    for name, c in s.get("channels", {}).items():
        if c:
            rows.append((f"channel {name}", f"delay mean {c['mean_delay_s']:.3f} s, max {c['max_delay_s']:.3f} s; "
                         f"lost {c['loss_fraction']:.2%}, longest burst {c['longest_burst']:.0f}"))
    for name, d in s.get("device", {}).items():
        rows.append((f"device {name}", f"{d['received']:.0f} states, {d['late']:.0f} late steps, "
                     f"{sum(d['refused'].values()):.0f} datagrams refused, {d['saturated']:.0f} steps saturated, "
                     f"{d['outages']:.0f} outages ({d['outage_time']:.2f} s)"))
    width = max(len(k) for k, _ in rows)
    for k, v in rows:
        print(f"{k:<{width}}  {v}")
    print("wrote " + ", ".join(str(f) for f in files))


def _reference(args: argparse.Namespace) -> int:
    from hsi_cosim import scenario
    from hsi_cosim.studies.run import reference

    sc = _checked(scenario.load(args.scenario, {"experiment.stop_time": args.stop_time}, args.fmu_dir))
    out = _output_folder("--out", Path(args.out) if args.out else Path("results") / f"{sc.name}_reference")
    args.interruption.check()
    return _finish(sc, reference(sc, args.step, args.interruption), out, args, "reference")


def _linearize(args: argparse.Namespace) -> int:
    from hsi_cosim import scenario
    from hsi_cosim.studies import linearized

    sc = _checked(scenario.load(args.scenario, {"experiment.stop_time": args.stop_time}, args.fmu_dir))
    out = _output_folder("--out", Path(args.out) if args.out else Path("results") / f"{sc.name}_linear")
    rows, summary = linearized.study(sc, args.delays, args.pade, args.step)
    files = linearized.write(rows, summary, out)
    print(f"{len(rows)} cases at t = {', '.join(f'{t:g}' for t in summary['segment_ends_s'])} s: largest Re of "
          f"the modes the delays move {summary['max_real_delayed']:.3g} 1/s ({summary['unstable_cases']} cases "
          f"unstable); spectral abscissa per segment end "
          f"{', '.join(f'{v:.3g}' for v in summary['max_real'].values())} 1/s, the same for every delay to "
          f"{summary['max_real_spread']:.1g}")
    print("wrote " + ", ".join(map(str, files)))
    return 0


def _convergence(args: argparse.Namespace) -> int:
    from hsi_cosim import scenario
    from hsi_cosim.studies import convergence

    steps = args.steps
    stop = {"experiment.stop_time": args.stop_time}
    base = scenario.load(args.scenario, stop, args.fmu_dir)  # bad input fails here, first
    interval = convergence.common_interval([*steps, args.reference_step], base.output_interval)

    def load(h: float) -> scenario.Scenario:
        overrides = {**stop, "experiment.step": h, "experiment.output_interval": interval}
        return scenario.load(args.scenario, overrides, args.fmu_dir)

    for h in steps:
        load(h)  # every step must give a valid scenario, before anything runs
    out = _output_folder("--out", Path(args.out) if args.out else Path("results") / "convergence")
    rows, _ = convergence.study(load, steps, args.reference_step, args.interruption)
    if args.interruption.requested:
        print(f"hsi-cosim: convergence study interrupted by {args.interruption.name}; nothing written",
              file=sys.stderr)
        return args.interruption.exit_status
    files = convergence.write(rows, out)
    print(convergence.table(rows))
    best = convergence.largest_accurate_step(rows)
    print(f"largest step with max error below 0.5 % of every signal's range: {best if best else 'none'}")
    print("wrote " + ", ".join(map(str, files)))
    return 0


def _sweep(args: argparse.Namespace) -> int:
    from hsi_cosim.studies.sweep import run_sweep, security

    tls = {"ca_file": args.tls_ca_file, "cert": args.tls_cert, "key": args.tls_key}
    try:
        security(args.scheduler, tls)
    except ValueError as exc:
        raise InputError("--scheduler", args.scheduler or "", str(exc)) from None
    out = _output_folder("--out", Path(args.out) if args.out else Path("results") / Path(args.sweep).stem)
    rows, meta = run_sweep(Path(args.sweep), out, args.scheduler, args.workers, args.fmu_dir, not args.quiet, tls)
    print(f"{meta['cases']} cases on {meta['workers']} workers in {meta['wall_time_s']:.1f} s: "
          f"{meta['settled']} settled, {meta['failed']} failed; wrote {out}")
    if meta["failed"] == meta["cases"]:
        print(f"hsi-cosim: every case of the sweep failed ({meta['failed']} of {meta['cases']}); see "
              f"{out / 'sweep.csv'}", file=sys.stderr)
        return 1
    return 0


def _export(args: argparse.Namespace) -> int:
    from hsi_cosim import scenario
    from hsi_cosim.scenario import ssp_write

    sc = scenario.load(args.scenario, {"experiment.algorithm": args.algorithm}, args.fmu_dir)
    target = ssp_write.export(sc, Path(args.output), args.format)
    print(f"wrote {target} ({args.format}: {len(sc.instances)} FMUs, {len(sc.connections)} connections, "
          f"step {sc.experiment.step:g} s)")
    return 0


def _validate(args: argparse.Namespace) -> int:
    from hsi_cosim import scenario

    sc = _checked(scenario.load(args.scenario, None, args.fmu_dir))
    print(f"{args.scenario}: valid ({len(sc.instances)} instances, {len(sc.connections)} scalar connections, "
          f"{sc.experiment.steps} steps of {sc.experiment.step:g} s)")
    return 0


def _build(args: argparse.Namespace) -> int:
    from fmu_build import DEFAULT_FMU_DIR, build_all

    out = args.out or args.fmu_dir or DEFAULT_FMU_DIR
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


def _info(args: argparse.Namespace) -> int:
    from fmu_build import FMU_TYPES
    from hsi_cosim.info import describe

    tables = [describe(fmu, args.fmu_dir, markdown=args.markdown) for fmu in args.fmu or FMU_TYPES]
    print("\n\n".join(tables))
    return 0


def _output_options(p: argparse.ArgumentParser, default_out: str) -> None:
    """The options that run, live and reference share."""
    p.add_argument("--out", help=f"output folder (default: {default_out})")
    p.add_argument("--stop-time", type=_time, help="stop time [s]")
    p.add_argument("--no-plots", action="store_true", help="skip the figures")
    p.add_argument("--quiet", action="store_true", help="no progress bar and no summary table")


def _device_options(p: argparse.ArgumentParser) -> None:
    """The options of runs that may hold a DeviceBridge (run, live)."""
    p.add_argument("--stop-if-link-lost", action="store_true",
                   help="end the run (partial results, exit 1) when a device link is lost")


class _UsageError(Exception):
    """A command line argparse refused; its message names the option."""


class _Parser(argparse.ArgumentParser):
    def error(self, message: str) -> None:  # one line, exit 2 (argparse would print the usage too)
        raise _UsageError(message)


def _floats(text: str) -> list[float]:
    """Comma-separated numbers (argparse refuses the option, naming it, if one is not a number)."""
    try:
        return [float(x) for x in text.split(",")]
    except ValueError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers, got {text!r}") from None


def _float(text: str) -> float:
    """The number in text, NaN if there is none (refused by the callers as not finite)."""
    try:
        return float(text)
    except ValueError:
        return math.nan


def _seconds(text: str) -> float:
    """A finite duration > 0 s."""
    value = _float(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number of seconds > 0, got {text!r}")
    return value


def _time(text: str) -> float:
    """A finite time in s."""
    value = _float(text)
    if not math.isfinite(value):
        raise argparse.ArgumentTypeError(f"expected a finite time in seconds, got {text!r}")
    return value


def _steps(text: str) -> list[float]:
    """Comma-separated durations > 0 s."""
    try:
        return [_seconds(part) for part in text.split(",")]
    except argparse.ArgumentTypeError:
        raise argparse.ArgumentTypeError(f"expected comma-separated numbers of seconds > 0, got {text!r}") from None


def _positive(text: str) -> float:
    """A finite number > 0."""
    value = _float(text)
    if not (math.isfinite(value) and value > 0):
        raise argparse.ArgumentTypeError(f"expected a finite number > 0, got {text!r}")
    return value


def _delays(text: str) -> list[float]:
    """Comma-separated delays >= 0 s."""
    try:
        values = [_float(part) for part in text.split(",")]
    except argparse.ArgumentTypeError:
        values = []
    if not values or not all(math.isfinite(v) and v >= 0 for v in values):
        raise argparse.ArgumentTypeError(f"expected comma-separated delays >= 0 s, got {text!r}")
    return values


def _count(text: str) -> int:
    if not text.isdigit() or int(text) < 1:
        raise argparse.ArgumentTypeError(f"expected a whole number >= 1, got {text!r}")
    return int(text)


def parser() -> argparse.ArgumentParser:
    p = _Parser(prog="hsi-cosim", description="FMI co-simulation of bilateral human-swarm "
                                "interaction with constant time delay (Liu).")
    p.add_argument("--fmu-dir", help="folder of built FMUs (default: $HSI_COSIM_FMU_DIR or ~/.cache/hsi-cosim/fmus)")
    sub = p.add_subparsers(dest="command", required=True)
    r = sub.add_parser("run", help="run a scenario and write results, summary and figures")
    r.add_argument("scenario")
    _output_options(r, "results/<scenario name>")
    r.add_argument("--algorithm", choices=["gauss-seidel", "jacobi"])
    r.add_argument("--step", type=_seconds, help="communication step [s]")
    r.add_argument("--storage", action="store_true", help="compute the storage function V(t) of eq. (14)")
    _device_options(r)
    r.add_argument("--fmi-version", type=int, choices=[2, 3], help="build the FMUs as FMI 2.0 or 3.0 (overrides "
                   "the scenario's fmi_version)")
    r.set_defaults(func=_run)
    lv = sub.add_parser("live", help="a run paced to the wall clock (real-time factor 1 or --rtf)")
    lv.add_argument("scenario")
    _output_options(lv, "results/<scenario name>_live")
    lv.add_argument("--rtf", type=_positive, default=1.0, help="simulated seconds per wall-clock second (default 1)")
    lv.add_argument("--stop-if-late", action="store_true",
                    help="stop (partial results, exit 1) once a point is 10 steps behind the wall clock")
    lv.add_argument("--view", action="store_true", help="a window with the swarm and the task functions, ~30 fps")
    lv.add_argument("--view-snapshot", metavar="PNG", help="draw the view off-screen; write its last frame here")
    lv.add_argument("--mouse", action="store_true",
                    help="with --view: drag the target in the view; the human's spring-damper pulls the arm to it")
    _device_options(lv)
    lv.set_defaults(func=_live)
    em = sub.add_parser("device-emulator", help="the master arm and its scripted human as a UDP device")
    em.add_argument("scenario", help="a scenario whose master_arm and human roles give the arm and the human")
    em.add_argument("--port", type=int, default=DEFAULT_PORT, help="UDP port (default: %(default)s; 0: any free port)")
    em.add_argument("--host", default="127.0.0.1", help="local address to listen on (default: %(default)s; "
                    "outside loopback a key is required)")
    em.add_argument("--key-file", help="file holding the shared key as hex (default: $HSI_COSIM_DEVICE_KEY, if set)")
    em.add_argument("--u-max", type=_floats, default=None, metavar="U1,U2,U3",
                    help="torque limit per joint, N.m (default: the DeviceBridge's, the Phantom Omni's)")
    em.add_argument("--link-timeout", type=float, default=0.1,
                    help="seconds without a valid torque after which the arm goes limp (default: %(default)s)")
    em.add_argument("--loss", type=float, default=0.0, help="probability of dropping a reply")
    em.add_argument("--reorder", type=float, default=0.0, help="probability of holding a reply back one step")
    em.add_argument("--seed", type=int, default=0)
    em.set_defaults(func=_device_emulator)
    ref = sub.add_parser("reference", help="the same scenario as one monolithic delay ODE (no FMI), RK4")
    ref.add_argument("scenario")
    _output_options(ref, "results/<scenario name>_reference")
    ref.add_argument("--step", type=_seconds, default=0.001, help="RK4 step [s] (default: %(default)s)")
    ref.set_defaults(func=_reference)
    c = sub.add_parser("convergence", help="co-simulation error against the reference per communication step")
    c.add_argument("scenario")
    c.add_argument("--steps", type=_steps, default=[0.02, 0.01, 0.005, 0.002, 0.001],
                   help="communication steps [s], comma-separated")
    c.add_argument("--reference-step", type=_seconds, default=0.001, help="RK4 step of the reference [s]")
    c.add_argument("--stop-time", type=_time, help="stop time [s]")
    c.add_argument("--out", help="output folder (default: results/convergence)")
    c.set_defaults(func=_convergence)
    lin = sub.add_parser("linearize", help="the loop linearized at each segment end: eigenvalues over delays")
    lin.add_argument("scenario")
    lin.add_argument("--delays", type=_delays, default=[0.0, 0.25, 0.5, 1.0, 2.0, 3.0, 4.0],
                     help="T_l and T_r values [s], comma-separated (default: 0 to 4 s)")
    lin.add_argument("--pade", type=_count, default=6, help="order of the Padé approximants (default: %(default)s)")
    lin.add_argument("--step", type=_seconds, default=0.01, help="RK4 step of the reference [s] (default: %(default)s)")
    lin.add_argument("--stop-time", type=_time, help="stop time [s]")
    lin.add_argument("--out", help="output folder (default: results/<scenario name>_linear)")
    lin.set_defaults(func=_linearize)
    sw = sub.add_parser("sweep", help="a grid or list of runs on Dask")
    sw.add_argument("sweep")
    sw.add_argument("--scheduler", help="address of an existing Dask scheduler, e.g. tcp://host:8786 or "
                    "tls://host:8786 (encrypted: with the --tls-* files or Dask's distributed.comm.tls configuration)")
    sw.add_argument("--tls-ca-file", help="PEM file of the CA that signed the scheduler's certificate")
    sw.add_argument("--tls-cert", help="PEM file of this client's certificate (and key, if no --tls-key)")
    sw.add_argument("--tls-key", help="PEM file of this client's private key")
    sw.add_argument("--workers", type=_count, help="local worker processes (default: the number of cores)")
    sw.add_argument("--out", help="output folder (default: results/<sweep name>)")
    sw.add_argument("--quiet", action="store_true")
    sw.set_defaults(func=_sweep)
    v = sub.add_parser("validate", help="check a scenario and its FMUs without simulating")
    v.add_argument("scenario")
    v.set_defaults(func=_validate)
    b = sub.add_parser("build", help="build the FMUs (of a scenario, or the default set)")
    b.add_argument("scenario", nargs="?")
    b.add_argument("--out", help="output folder")
    b.add_argument("--fmi-version", type=int, choices=[2, 3],
                   help="FMI 2.0 (pythonfmu, the default) or FMI 3.0 (pythonfmu3, vectors as array variables); "
                        "with a scenario, overrides its fmi_version")
    b.set_defaults(func=_build)
    i = sub.add_parser("info", help="variables of FMUs (.fmu files or built-in types; default: every built-in type)")
    i.add_argument("fmu", nargs="*")
    i.add_argument("--markdown", action="store_true", help="a Markdown table")
    i.set_defaults(func=_info)
    e = sub.add_parser("export-ssp", help="export a scenario as an SSP archive or an OSP folder")
    e.add_argument("scenario")
    e.add_argument("-o", "--output", required=True, help="the .ssp file (or, for osp, the folder) to write")
    e.add_argument("--format", choices=["ssp", "osp"], default="ssp")
    e.add_argument("--algorithm", choices=["gauss-seidel", "jacobi"], help="override the scenario's algorithm")
    e.set_defaults(func=_export)
    return p


def main(argv: list[str] | None = None) -> int:
    try:
        args = parser().parse_args(argv)
    except _UsageError as exc:
        print(f"hsi-cosim: error: {exc}", file=sys.stderr)
        return 2
    with signals_caught() as args.interruption:
        try:
            if args.fmu_dir:
                _output_folder("--fmu-dir", Path(args.fmu_dir))
            return args.func(args)
        except InputError as exc:
            print(f"hsi-cosim: error: {exc}", file=sys.stderr)
            return 2
        except Interrupted as exc:
            print(f"hsi-cosim: {exc} before the run; nothing written", file=sys.stderr)
            return 128 + exc.signum
        except BrokenPipeError:  # e.g. `hsi-cosim info SwarmPlant | head -5`
            sys.stdout = open(os.devnull, "w")  # nothing more reaches the closed pipe
            return 0


def entry() -> None:
    """Console script: main(), then leave without tearing the interpreter down.

    The pythonfmu libraries stay loaded for the life of the process (see
    hsi_cosim.engine.fmu.FmuInstance.close); tearing the interpreter down with them
    loaded can abort in their destructors after all work is done (seen for FMUs
    loaded from an SSP archive). Every file is written and closed by now.
    """
    code = main()
    sys.stdout.flush()
    sys.stderr.flush()
    atexit._run_exitfuncs()  # our own clean-up (extracted FMUs) still runs
    os._exit(code)


if __name__ == "__main__":
    entry()
