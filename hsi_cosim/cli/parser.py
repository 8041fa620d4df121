"""The command line's parser: one function per subcommand adds it, with its options and its command."""
from __future__ import annotations

import argparse

from components.device import DEFAULT_PORT
from fmu_build.build import FMI_VERSIONS
from hsi_cosim.cli import commands
from hsi_cosim.cli.options import (
    MAX_PADE,
    Parser,
    count,
    couplings,
    delays,
    device_options,
    durations,
    numbers,
    output_options,
    pade_order,
    real_time_factor,
    seconds,
    time_s,
)
from hsi_cosim.engine import ALGORITHM_NAMES
from hsi_cosim.engine.coupling import COUPLINGS


def _run_options(p: argparse.ArgumentParser) -> None:
    """What a run is made of, for run and live alike."""
    p.add_argument("--algorithm", choices=ALGORITHM_NAMES)
    p.add_argument("--step", type=seconds, help="communication step [s]")
    p.add_argument("--coupling", choices=COUPLINGS, help="how inputs follow their sources between communication "
                   "points, for the connections that name none (default: the scenario's, else hold)")
    p.add_argument("--storage", action="store_true", help="compute the storage function V(t) of eq. (14)")
    device_options(p)
    p.add_argument("--fmi-version", type=int, choices=FMI_VERSIONS, help="build the FMUs as FMI 2.0 or 3.0 "
                   "(overrides the scenario's fmi_version)")


def _run_parser(sub: argparse._SubParsersAction) -> None:
    r = sub.add_parser("run", help="run a scenario and write results, summary and figures")
    r.add_argument("scenario")
    output_options(r, "results/<scenario name>")
    _run_options(r)
    r.set_defaults(func=commands.run)


def _live_parser(sub: argparse._SubParsersAction) -> None:
    lv = sub.add_parser("live", help="a run paced to the wall clock (real-time factor 1 or --rtf)")
    lv.add_argument("scenario")
    output_options(lv, "results/<scenario name>_live")
    lv.add_argument("--rtf", type=real_time_factor, default=1.0, help="simulated seconds per wall-clock second "
                    "(default: %(default)s)")
    lv.add_argument("--stop-if-late", action="store_true",
                    help="stop (partial results, exit 1) once a point is 10 steps behind the wall clock")
    lv.add_argument("--view", action="store_true", help="a window with the swarm and the task functions, ~30 fps")
    lv.add_argument("--view-snapshot", metavar="PNG", help="draw the view off-screen; write its last frame here")
    lv.add_argument("--mouse", action="store_true",
                    help="with --view: drag the target in the view; the human's spring-damper pulls the arm to it")
    _run_options(lv)
    lv.set_defaults(func=commands.live)


def _emulator_parser(sub: argparse._SubParsersAction) -> None:
    em = sub.add_parser("device-emulator", help="the master arm and its scripted human as a UDP device (or, with "
                        "--ros, on a ROS 2 haptic driver's topics)")
    em.add_argument("scenario", help="a scenario whose master_arm and human roles give the arm and the human")
    em.add_argument("--port", type=int, default=DEFAULT_PORT, help="UDP port (default: %(default)s; 0: any free port)")
    em.add_argument("--host", default="127.0.0.1", help="local address to listen on (default: %(default)s; "
                    "outside loopback a key is required)")
    em.add_argument("--key-file", help="file holding the shared key as hex (default: $HSI_COSIM_DEVICE_KEY, if set)")
    em.add_argument("--u-max", type=numbers, default=None, metavar="U1,U2,U3",
                    help="torque limit per joint, N.m (default: the DeviceBridge's, the Phantom Omni's)")
    em.add_argument("--link-timeout", type=float, default=0.1,
                    help="seconds without a valid torque after which the arm goes limp (default: %(default)s)")
    em.add_argument("--loss", type=float, default=0.0, help="probability of dropping a reply")
    em.add_argument("--reorder", type=float, default=0.0, help="probability of holding a reply back one step")
    em.add_argument("--seed", type=int, default=0)
    ros = em.add_argument_group("ROS 2 (docs/ros2.md): the topics of a Phantom Omni / Geomagic Touch driver")
    ros.add_argument("--ros", action="store_true", help="serve a driver's ROS 2 topics instead of UDP")
    ros.add_argument("--driver", default="omni_common", help="the driver's conventions: omni_common, phantom_omni "
                     "or geomagic_touch (default: %(default)s)")
    ros.add_argument("--joint-states", default="phantom/joint_states", help="default: %(default)s")
    ros.add_argument("--force-topic", default="phantom/force_feedback", help="default: %(default)s")
    ros.add_argument("--domain-id", type=int, default=0, help="DDS domain id (default: %(default)s)")
    ros.add_argument("--rate", type=float, default=1000.0, help="joint states per second (default: %(default)s)")
    em.set_defaults(func=commands.device_emulator)


def _ros_swarm_parser(sub: argparse._SubParsersAction) -> None:
    rs = sub.add_parser("ros-swarm", help="the swarm's robots on ROS 2 topics, for a run with a RosSwarm instance")
    rs.add_argument("scenario", help="a scenario with a RosSwarm instance (its topics, robots and parameters)")
    rs.add_argument("--instance", help="the RosSwarm instance to serve (default: the scenario's only one)")
    rs.add_argument("--rate", type=float, default=1000.0,
                    help="free running (lockstep 0): steps per second of wall time (default: %(default)s)")
    rs.add_argument("--link-timeout", type=float, default=0.25,
                    help="seconds without a command after which every robot's force is zero (default: %(default)s)")
    rs.set_defaults(func=commands.ros_swarm)


def _reference_parser(sub: argparse._SubParsersAction) -> None:
    ref = sub.add_parser("reference", help="the same scenario as one monolithic delay ODE (no FMI), RK4")
    ref.add_argument("scenario")
    output_options(ref, "results/<scenario name>_reference")
    ref.add_argument("--step", type=seconds, default=0.001, help="RK4 step [s] (default: %(default)s)")
    ref.set_defaults(func=commands.reference)


def _convergence_parser(sub: argparse._SubParsersAction) -> None:
    c = sub.add_parser("convergence", help="co-simulation error against the reference per communication step")
    c.add_argument("scenario")
    c.add_argument("--steps", type=durations, default=[0.02, 0.01, 0.005, 0.002, 0.001],
                   help="communication steps [s], comma-separated")
    c.add_argument("--reference-step", type=seconds, default=0.001, help="RK4 step of the reference [s]")
    c.add_argument("--coupling", type=couplings, default=["hold"], metavar="ORDER[,ORDER...]",
                   help=f"coupling orders to compare, comma-separated ({', '.join(COUPLINGS)}; default: hold)")
    c.add_argument("--stop-time", type=time_s, help="stop time [s]")
    c.add_argument("--out", help="output folder (default: results/convergence)")
    c.set_defaults(func=commands.convergence)


def _linearize_parser(sub: argparse._SubParsersAction) -> None:
    lin = sub.add_parser("linearize", help="the loop linearized at each segment end: eigenvalues over delays")
    lin.add_argument("scenario")
    lin.add_argument("--delays", type=delays, default=[0.0, 0.25, 0.5, 1.0, 2.0, 3.0, 4.0],
                     help="T_l and T_r values [s], comma-separated (default: 0 to 4 s)")
    lin.add_argument("--pade", type=pade_order, default=6, help="order of the Padé approximants, 1 to "
                     f"{MAX_PADE} (default: %(default)s)")
    lin.add_argument("--step", type=seconds, default=0.01, help="RK4 step of the reference [s] (default: %(default)s)")
    lin.add_argument("--stop-time", type=time_s, help="stop time [s]")
    lin.add_argument("--out", help="output folder (default: results/<scenario name>_linear)")
    lin.set_defaults(func=commands.linearize)


def _sweep_parser(sub: argparse._SubParsersAction) -> None:
    sw = sub.add_parser("sweep", help="a grid or list of runs on Dask")
    sw.add_argument("sweep")
    sw.add_argument("--scheduler", help="address of an existing Dask scheduler, e.g. tcp://host:8786 or "
                    "tls://host:8786 (encrypted: with the --tls-* files or Dask's distributed.comm.tls configuration)")
    sw.add_argument("--tls-ca-file", help="PEM file of the CA that signed the scheduler's certificate")
    sw.add_argument("--tls-cert", help="PEM file of this client's certificate (and key, if no --tls-key)")
    sw.add_argument("--tls-key", help="PEM file of this client's private key")
    sw.add_argument("--workers", type=count, help="local worker processes (default: the number of cores)")
    sw.add_argument("--out", help="output folder (default: results/<sweep name>)")
    sw.add_argument("--coupling", choices=COUPLINGS, help="the coupling order of every case, for the connections that "
                    "name none")
    sw.add_argument("--fresh", action="store_true", help="run every case again, ignoring the results stored in "
                                                         "<out>/cases by an earlier (or interrupted) run")
    sw.add_argument("--quiet", action="store_true", help="no progress bar")
    sw.set_defaults(func=commands.sweep)


def _fmu_parsers(sub: argparse._SubParsersAction) -> None:
    """validate, build, info and export-ssp: the commands about FMUs and exchange formats."""
    v = sub.add_parser("validate", help="check a scenario and its FMUs without simulating")
    v.add_argument("scenario")
    v.set_defaults(func=commands.validate)
    b = sub.add_parser("build", help="build the FMUs (of a scenario, or the default set)")
    b.add_argument("scenario", nargs="?")
    b.add_argument("--out", help="output folder")
    b.add_argument("--fmi-version", type=int, choices=FMI_VERSIONS,
                   help="FMI 2.0 (pythonfmu, the default) or FMI 3.0 (pythonfmu3, vectors as array variables); "
                        "with a scenario, overrides its fmi_version")
    b.add_argument("--prune", action="store_true",
                   help="remove from the FMU folder the builds of older sources, export leftovers and dead partial "
                        "files (each structure's newest build is kept), then stop")
    b.set_defaults(func=commands.build)
    i = sub.add_parser("info", help="variables of FMUs (.fmu files or built-in types; default: every built-in type)")
    i.add_argument("fmu", nargs="*")
    i.add_argument("--markdown", action="store_true", help="a Markdown table")
    i.set_defaults(func=commands.info)
    e = sub.add_parser("export-ssp", help="export a scenario as an SSP archive or an OSP folder")
    e.add_argument("scenario")
    e.add_argument("-o", "--output", required=True, help="the .ssp file (or, for osp, the folder) to write")
    e.add_argument("--format", choices=["ssp", "osp"], default="ssp")
    e.add_argument("--algorithm", choices=[*ALGORITHM_NAMES, "ecco"], help="override the scenario's algorithm; ecco "
                   "(with --format osp): libcosim's energy-conserving algorithm over the power bonds")
    e.set_defaults(func=commands.export)


def parser() -> argparse.ArgumentParser:
    p = Parser(prog="hsi-cosim", description="FMI co-simulation of bilateral human-swarm "
                                "interaction with constant time delay (Liu).")
    p.add_argument("--fmu-dir", help="folder of built FMUs (default: $HSI_COSIM_FMU_DIR or ~/.cache/hsi-cosim/fmus)")
    sub = p.add_subparsers(dest="command", required=True)
    for add in (_run_parser, _live_parser, _emulator_parser, _ros_swarm_parser, _reference_parser, _convergence_parser,
                _linearize_parser, _sweep_parser, _fmu_parsers):
        add(sub)
    return p
