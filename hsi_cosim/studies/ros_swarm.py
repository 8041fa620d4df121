"""``hsi-cosim ros-swarm``: n robots of the paper's dynamics (3)-(4) as ROS 2 nodes' topics (docs/ros2.md).

The swarm's counterpart of ``device-emulator``: it serves the robots that a scenario's RosSwarm instance
names (its pattern, command kind, domain and interface), with that instance's m, c, q_r_0 and dq_r_0. It
subscribes to each robot's command and publishes its state (nav_msgs/Odometry, or PoseStamped and
TwistStamped), integrated exactly as the
SwarmPlant FMU does (swarm.ZohSwarm: the zero-order-hold discretization; components/kernels.py's step
where numba is there), so a run with RosSwarm in lockstep reproduces the run with SwarmPlant.

Lockstep (the instance's ``lockstep`` 1): each rosgraph_msgs/Clock on /clock is the time to advance to.
A clock later than the swarm's time integrates the robots to it under the commands of the step (it waits,
at most ``COMMAND_WAIT_S``, until every robot has a command newer than the last clock; one still missing
is held and counted ``late``) and publishes their states stamped with it; a clock not later (a new run's
start) resets the swarm to its initial state at that time and publishes it. Free running (``lockstep``
0): the swarm advances in wall time at ``rate`` Hz under the newest commands and publishes its states.
A robot whose command is not finite is given zero force (``invalid``); when no command has come from
the host for ``link_timeout``, every robot's force is zero until commands come back. A velocity command
(twist) is met exactly: the force that brings the robot to it at the step's end under (3)-(4).
"""
from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

import numpy as np

from components import swarm
from components.compiled import KERNELS
from components.ros2 import link, robots
from components.ros2.messages import nanoseconds
from hsi_cosim.errors import InputError
from hsi_cosim.scenario.loader import Scenario

COMMAND_WAIT_S = 0.5  # the longest wait, at a clock, for the step's commands
POLL_S = 0.05  # the longest wait for a sample: how often a stop is looked for


def ros_instance(sc: Scenario, name: str | None = None) -> str:
    """The RosSwarm instance of a scenario (the one named, or the only one); InputError otherwise."""
    found = [n for n, t in sc.fmu_types.items() if t == "RosSwarm"]
    if name is not None:
        if name not in found:
            raise InputError(sc.source, "instances", f"no RosSwarm instance {name!r} (it has {found or 'none'})")
        return name
    if len(found) != 1:
        raise InputError(sc.source, "instances", f"expected one RosSwarm instance to serve, found {found or 'none'}"
                         + (" (name one with --instance)" if found else ""))
    return found[0]


class SwarmSimulator:
    """The robots of ``sc``'s RosSwarm instance on DDS; ``serve`` runs until ``stopped`` is set."""

    def __init__(self, sc: Scenario, instance: str | None = None, rate: float = 1000.0,
                 link_timeout: float = 0.25, warn: Callable[[str], None] = print) -> None:
        self.instance = inst = ros_instance(sc, instance)
        p = lambda name: sc.parameter(inst, name)  # noqa: E731
        self.n, self.r = sc.structural(inst, "robots"), sc.structural(inst, "dims")
        pattern, command = p("pattern"), p("command")
        for field, why in (("pattern", robots.check_pattern(pattern)), ("domain_id", link.check_domain(
                p("domain_id"))), ("interface", link.check_interface(p("interface")))):
            if why is not None:
                raise InputError(sc.source, f"instances.{inst}.parameters.{field}", why)
        for field, kinds in (("command", robots.COMMANDS), ("state", robots.STATES)):
            if p(field) not in kinds:
                raise InputError(sc.source, f"instances.{inst}.parameters.{field}", f"one of {', '.join(kinds)}")
        if not rate > 0.0:
            raise InputError("--rate", str(rate), "a rate in Hz > 0")
        if not link_timeout > 0.0:
            raise InputError("--link-timeout", str(link_timeout), "seconds > 0")
        self.m, self.c = np.array(p("m"), dtype=float), np.array(p("c"), dtype=float)
        if np.any(self.m <= 0.0) or np.any(self.c < 0.0):
            raise InputError(sc.source, f"instances.{inst}.parameters.m", "masses > 0 and dampings >= 0")
        self.q0, self.dq0 = np.array(p("q_r_0"), dtype=float), np.array(p("dq_r_0"), dtype=float)
        self.lockstep, self.rate, self.link_timeout = bool(p("lockstep")), rate, link_timeout
        self.domain_id, self.interface = int(p("domain_id")), p("interface")
        self.zoh = swarm.ZohSwarm(self.m, self.c, self.r)
        kind = robots.COMMANDS[command]
        self.velocity = kind.suffix == "cmd_vel"
        self._command = robots.Incoming(kind, self.r)
        self.link = link.Link(self.domain_id, self.interface, warn)
        self.commands = [self.link.reader(robots.topic(pattern, i + 1, kind), kind.ros_type) for i in range(self.n)]
        self.states = [robots.StatePublisher(self.link, pattern, i + 1, p("state"), self.r) for i in range(self.n)]
        self.clock = self.link.reader(robots.CLOCK_TOPIC, robots.CLOCK_TYPE) if self.lockstep else None
        self.wait_clock = self.link.waitset([self.clock]) if self.clock is not None else None
        self.wait_command = self.link.waitset(self.commands)
        self.command = np.zeros(self.n * self.r)  # the commands held: forces, or velocities to reach
        self._zero = np.zeros(self.n * self.r)
        self.fresh = np.zeros(self.n, dtype=bool)  # a command came since the last clock
        self.steps = self.runs = self.late = self.invalid = self.outages = 0
        self._last_command = time.monotonic()
        self.limp = False
        self.reset(0)
        if KERNELS is not None:  # compiled (or loaded) now, not inside a run's first step, which has a timeout
            KERNELS.zoh_step(self.q.copy(), self.dq.copy(), *(self._zero,) * 6, self.zoh.terms(1e-3))
        self.stopped = threading.Event()

    def reset(self, t_ns: int) -> None:
        self.q, self.dq, self.t_ns = self.q0.copy(), self.dq0.copy(), t_ns
        self.command[:] = 0.0

    def _take_commands(self) -> None:
        r = self.r
        for i, reader in enumerate(self.commands):
            for values in reader.take():
                v = self._command.vector(values)
                if not all(map(math.isfinite, v)):
                    self.invalid += 1
                    v = [0.0] * r
                self.command[i * r:(i + 1) * r] = v
                self.fresh[i] = True
                self._last_command = time.monotonic()
                self.limp = False

    def advance(self, t_ns: int) -> None:
        """Integrate the robots to t_ns under the commands held (zero force while the host is silent)."""
        h = (t_ns - self.t_ns) / 1e9
        if time.monotonic() - self._last_command >= self.link_timeout and not self.limp:
            self.limp, self.outages = True, self.outages + 1
        terms = self.zoh.terms(h)
        if self.limp:
            u = np.zeros_like(self.command)
        elif self.velocity:  # the force that reaches the velocity v at the step's end: v = p21 q + p22 dq + g2 u
            _, _, p21, p22, _, g2 = terms[:6]
            u = (self.command - p21 * self.q - p22 * self.dq) / g2
        else:
            u = self.command
        if KERNELS is not None:
            KERNELS.zoh_step(self.q, self.dq, u, *(self._zero,) * 5, terms)
        else:
            self.q, self.dq = self.zoh.step(self.q, self.dq, u, h)
        self.t_ns = t_ns
        self.steps += 1

    def publish(self) -> None:
        r, q, dq = self.r, self.q.tolist(), self.dq.tolist()
        for i, robot in enumerate(self.states):
            robot.publish(q[i * r:(i + 1) * r], dq[i * r:(i + 1) * r], self.t_ns)

    def _on_clock(self, t_ns: int) -> None:
        if t_ns <= self.t_ns or self.steps == 0 and self.runs == 0:
            self.reset(t_ns)  # a new run's start: the initial state
            self.runs += 1
            for reader in self.commands:
                reader.take(64)  # an earlier run's commands are not this one's
        else:
            self._take_commands()
            deadline = time.monotonic() + COMMAND_WAIT_S
            while not self.fresh.all() and time.monotonic() < deadline:
                self.wait_command(deadline - time.monotonic())
                self._take_commands()
            if not self.fresh.all():
                self.late += 1
            self.advance(t_ns)
        self.fresh[:] = False
        self.publish()

    def serve(self, stop: Callable[[], bool] | None = None) -> None:
        """Serve runs until ``stopped`` is set (or ``stop()`` says so)."""
        done = (lambda: self.stopped.is_set() or stop()) if stop else self.stopped.is_set
        if self.clock is not None:
            while not done():
                self.wait_clock(POLL_S)
                for values in self.clock.take():
                    self._on_clock(nanoseconds(*values))
            return
        period = 1.0 / self.rate
        start, k = time.monotonic(), 0
        while not done():
            k += 1
            self._take_commands()
            self.advance(self.t_ns + round(period * 1e9))
            self.publish()
            left = start + k * period - time.monotonic()
            if left > 0:
                self.stopped.wait(left)

    def close(self) -> None:
        self.stopped.set()
        self.link.close()
