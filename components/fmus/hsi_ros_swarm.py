"""FMU source: the swarm as ROS 2 robots (or a simulator of them) in the SwarmPlant's place, over DDS."""
from __future__ import annotations

import time

import numpy as np

from components import swarm
from components.fmus.slave_base import HsiSlave as Fmi2Slave  # the pythonfmu loader finds "class X(Fmi2Slave):"
from components.fmus.slave_base import ParameterError, Status, Var, positive, require
from components.fmus.swarm_common import plant_ports, robot_parameters
from components.ros2 import link, robots  # cyclonedds itself is imported only when a Link is made
from components.ros2.messages import stamp
from components.ros2.velocity import VelocityFilter

PEER_WAIT_S = 0.2  # how long exitInitializationMode looks for a peer when none has matched at all
PROBE_S = 0.1  # how long the check for a robot n + 1 on the peers' side waits (discovery between known peers)
COUNTS = {  # the link's counters, outputs
    "received": "Valid states accepted",
    "late": "Steps at which some robot sent no new state (free running)",
    "stale": "States refused for a stamp not later than the state held",
    "invalid": "States refused for non-finite or out-of-range values",
    "malformed": "Samples refused for their encoding",
    "saturated": "Steps whose command was clamped at f_max or v_max",
    "outages": "Times the link was lost",
}


class RosSwarm(Fmi2Slave):
    """n robots reached over ROS 2 topics (docs/ros2.md): commands out, odometry in.

    Robot i (1..n) lives in the namespace ``pattern`` with {i} = i. Each doStep(t, h)
    sends every robot its command for the step from u = u_r + u_e: with ``command``
    wrench (or wrench_stamped) the force u on <ns>/force, clamped element-wise at
    f_max; with twist (or twist_stamped) on <ns>/cmd_vel the velocity that the
    paper's robot m ddq + c dq = u (3)-(4) reaches at t + h from the state held under
    u held over the step, clamped at v_max. States come as nav_msgs/Odometry on
    <ns>/odom (x, y and, with dims 3, z; twist.linear the velocity), or with ``state``
    pose as geometry_msgs/PoseStamped on <ns>/pose and TwistStamped of the same stamp
    on <ns>/twist, or with pose_only the PoseStamped alone, dq_r then the backward
    difference of the positions over the stamps through a first-order low-pass of
    cutoff ``dq_cutoff`` (components/ros2/velocity.py). A state is taken
    only if finite, within |q| <= q_max and |dq| <= dq_max (else ``invalid``) and
    stamped later than the robot's state held (else ``stale``).

    ``lockstep`` 1 (simulators): the step's commands go out, then rosgraph_msgs/Clock
    t + h on /clock, the time to advance to; doStep waits, at most ``timeout`` of
    wall time, for every robot's state stamped t + h; one missing then is an error
    naming the robot, with zero commands sent to all. The clock at the start time
    (exitInitializationMode) asks the simulator to reset to its initial state and
    send it, stamped so. ``lockstep`` 0 (real robots): a step waits for nothing and
    holds each robot's newest state (``age``: the oldest held, wall time); when some
    robot has sent no valid state for ``link_timeout``, every robot gets zero commands
    at once and until states come back (``link_lost`` 1, ``outages`` counted).
    exitInitializationMode waits up to ``connect_timeout`` for the peers' topics to
    match and for every robot's first state, but only PEER_WAIT_S where no peer is
    there at all (a parameter check needs none); lockstep then connects at the first
    doStep, which fails naming the link after ``connect_timeout``. At terminate (the run's end, an error,
    Ctrl-C) every robot is sent one last zero command.

    The link (components/ros2/link.py) is on loopback only unless ``interface``
    names another (unauthenticated DDS: a warning says so); $CYCLONEDDS_URI, if set,
    is used instead. Feedthrough: none. Initial output: q_r_0, dq_r_0 until the
    robots' first states (read at exitInitializationMode).
    """

    STRUCTURE = {"robots": 8, "dims": 2}
    model_description = "Swarm of ROS 2 robots over DDS in place of the SwarmPlant"
    STATE = ("q", "dq", "stamps", "_taken", "_pending_start", "filters")
    # the link and its wall-clock times, and what configure derives
    NOT_STATE = ("link", "commands", "states", "wait", "zoh", "_last_valid", "_outage_start", "_outgoing",
                 "_force", "_clock", "_topics")

    @classmethod
    def interface(cls, structure: dict[str, int]) -> list[Var]:
        return [
            *plant_ports(structure),
            Var("age", "output", "Simulation time since the oldest state held was taken", "s"),
            *(Var(name, "output", why) for name, why in COUNTS.items()),
            Var("link_lost", "output", "1 while some robot has sent no valid state for link_timeout (zero "
                "commands sent), else 0"),
            *robot_parameters(structure),
            Var("pattern", "parameter", "Namespace of robot i, with {i} = 1..n", type="String", start="robot_{i}"),
            Var("command", "parameter", "Command kind: wrench, wrench_stamped (<ns>/force), twist or "
                "twist_stamped (<ns>/cmd_vel)", type="String", start="wrench"),
            Var("state", "parameter", "State kind: odometry (<ns>/odom), pose (PoseStamped on <ns>/pose with "
                "TwistStamped on <ns>/twist) or pose_only (PoseStamped alone)", type="String", start="odometry"),
            Var("dq_cutoff", "parameter", "pose_only: cutoff of the velocity estimate's low-pass", "Hz", start=20.0,
                min=0.0),
            Var("domain_id", "parameter", "DDS domain id (ROS_DOMAIN_ID)", start=0.0, min=0.0),
            Var("interface", "parameter", "Network interface ('': loopback only)", type="String", start=""),
            Var("lockstep", "parameter", "1: step a simulator by /clock and wait for its states; 0: free running",
                start=0.0, min=0.0),
            Var("timeout", "parameter", "Longest wait for a lockstep step's states", "s", start=2.0, min=0.0),
            Var("link_timeout", "parameter", "Wall time without a valid state after which the link is lost "
                "(free running)", "s", start=0.25, min=0.0),
            Var("connect_timeout", "parameter", "Longest wait for the peers and the first states", "s", start=1.0,
                min=0.0),
            Var("f_max", "parameter", "Force command limit per coordinate", "N", start=1000.0, min=0.0),
            Var("v_max", "parameter", "Velocity command limit per coordinate", "m/s", start=10.0, min=0.0),
            Var("q_max", "parameter", "Largest |coordinate| a state may report", "m", start=1.0e4, min=0.0),
            Var("dq_max", "parameter", "Largest |velocity| a state may report", "m/s", start=1.0e3, min=0.0),
        ]

    def configure(self) -> None:
        n, r = self.structure["robots"], self.structure["dims"]
        positive("m", self.m)
        require(r <= 3, "dims", f"a robot's state has at most 3 coordinates (x, y, z), got {r}")
        for name, why in (("pattern", robots.check_pattern(self.pattern)), ("domain_id", link.check_domain(
                self.domain_id)), ("interface", link.check_interface(self.interface))):
            require(why is None, name, str(why))
        require(self.state in robots.STATES, "state", f"must be one of {', '.join(robots.STATES)}, got "
                f"{self.state!r}")
        require(self.command in robots.COMMANDS, "command", f"must be one of {', '.join(robots.COMMANDS)}, got "
                f"{self.command!r}")
        require(self.lockstep in (0.0, 1.0), "lockstep", f"must be 1 or 0, got {self.lockstep:g}")
        require(not self.lockstep or self.timeout > 0.0, "timeout", "must be > 0 in lockstep (a wait of 0 never "
                "sees a state)")
        for name in ("link_timeout", "connect_timeout", "f_max", "v_max", "q_max", "dq_max", "dq_cutoff"):
            positive(name, getattr(self, name))
        self.zoh = swarm.ZohSwarm(self.m, self.c, r)
        self.q, self.dq = self.q_r_0.copy(), self.dq_r_0.copy()
        self.stamps = [-1] * n  # ns of each robot's state held
        self.filters = [VelocityFilter(self.dq_cutoff, self.dq_r_0[i * r:(i + 1) * r]) for i in range(n)] \
            if self.state == "pose_only" else None  # the velocities of robots that send poses only
        if getattr(self, "link", None) is not None:
            self.link.close()
        try:
            self.link = link.Link(int(self.domain_id), self.interface, lambda s: self.log(s, Status.warning))
        except ImportError as exc:
            raise ParameterError("command", f"the ROS 2 bridge needs the Python package cyclonedds (pip install "
                                 f"'hsi-cosim[ros]'): {exc}") from None
        kind = robots.COMMANDS[self.command]
        self._force = kind.suffix == "force"
        self._outgoing = [robots.Outgoing(kind, r) for _ in range(n)]
        self.commands = [self.link.writer(robots.topic(self.pattern, i + 1, kind), kind.ros_type) for i in range(n)]
        self.states = [robots.StateReceiver(self.link, self.pattern, i + 1, self.state, r) for i in range(n)]
        self._topics = [source.topic for source in self.states]
        self._clock = self.link.writer(robots.CLOCK_TOPIC, robots.CLOCK_TYPE) if self.lockstep else None
        self.wait = self.link.waitset([reader for source in self.states for reader in source.readers])
        self._last_valid = np.full(n, time.monotonic())
        self._taken = np.full(n, self.time)  # the simulation time at which each robot's state held was taken
        self._outage_start = 0.0
        self._pending_start = False  # lockstep: the first doStep connects (no peer at exitInitializationMode)

    def start(self) -> None:
        # a peer already there is waited for (connect_timeout) and checked now; none at all, for PEER_WAIT_S
        # only: a check of the parameters (hsi-cosim validate) needs no robots, and a lockstep run without
        # its simulator fails at its first doStep, naming the link
        matched = self.link.matched(self.connect_timeout, alone=PEER_WAIT_S)
        self._check_count(matched)
        self._taken[:] = self.time
        if self._clock is not None:
            self._pending_start = not matched
            if matched:
                self._reset()
            return
        missing = self._gather(None, time.monotonic() + (self.connect_timeout if matched else 0.0))
        if missing:  # free running: the safe state until every robot has spoken
            self._last_valid[missing] = -np.inf  # never valid: no step may call the link back before a state
            self.link_lost, self.outages = 1.0, self.outages + 1.0
            self.zero()
            self.log(f"{self.instance_name}: no state from robot {missing[0] + 1} ({self._topics[missing[0]]}) "
                     f"within connect_timeout = {self.connect_timeout:g} s; holding q_r_0, zero commands until "
                     f"every robot has sent one", Status.warning)

    def _reset(self) -> None:
        """Lockstep's start: the clock at the start time resets the simulator, which sends its initial states."""
        self._clock.write(list(stamp(self.time)))
        missing = self._gather(round(self.time * 1e9), time.monotonic() + self.connect_timeout)
        if missing:
            raise RuntimeError(f"{self.instance_name}: no initial state from {self._topics[missing[0]]} within "
                               f"connect_timeout = {self.connect_timeout:g} s")

    def _connect(self) -> None:
        """Lockstep with no peer at exitInitializationMode: the first doStep waits for it, and its initial state
        must be the one the outputs gave (q_r_0, dq_r_0)."""
        if not self.link.matched(self.connect_timeout):
            raise RuntimeError(f"no ROS 2 peer on {', '.join(self.link.unmatched()[:3])} within connect_timeout = "
                               f"{self.connect_timeout:g} s: start the robots' simulator (`hsi-cosim ros-swarm "
                               "SCENARIO`)")
        self._check_count(True)
        self._reset()
        self._pending_start = False
        if not (np.array_equal(self.q, self.q_r_0) and np.array_equal(self.dq, self.dq_r_0)):
            raise RuntimeError("the simulator's initial state is not q_r_0, dq_r_0, which the outputs gave before "
                               "it answered: give the scenario its robots' start (or start the simulator first)")

    def _check_count(self, matched: bool) -> None:
        """The peers serve as many robots as the scenario has (ParameterError naming the first odd one)."""
        n = len(self.states)
        served = [source.served() for source in self.states]
        if not matched and any(served):
            first, count = served.index(False), sum(served)
            raise ParameterError("robots", f"the peers serve {count} robots, not {n} ({self._topics[first]} has no "
                                 "publisher)")
        if matched:
            kind = robots.STATES[self.state][0]
            probe = self.link.reader(robots.topic(self.pattern, n + 1, kind), kind.ros_type)
            deadline = time.monotonic() + PROBE_S
            while time.monotonic() < deadline and not probe.entity.get_matched_publications():
                time.sleep(0.005)
            extra = bool(probe.entity.get_matched_publications())
            self.link.drop(probe)
            require(not extra, "robots", f"the peers serve more robots than {n} "
                    f"({robots.topic(self.pattern, n + 1, kind)} has a publisher)")

    def compute_outputs(self) -> None:
        self.q_r[:] = self.q
        self.dq_r[:] = self.dq
        self.age = float(self.time - self._taken.min())

    def _gather(self, t_ns: int | None, deadline: float) -> list[int]:
        """Take the robots' states until each has one stamped t_ns (any when None) or the deadline passes; the
        robots still without one."""
        waiting = list(range(len(self.states)))
        if t_ns is not None:  # lockstep: the states come only after the clock just sent, so none is there yet
            self.wait(deadline - time.monotonic())
        while True:
            waiting = [i for i in waiting if not self._take(i, t_ns)]
            left = deadline - time.monotonic()
            if not waiting or left <= 0.0:
                self.malformed = float(sum(source.malformed for source in self.states))
                return waiting
            self.wait(left)

    def _take(self, i: int, t_ns: int | None) -> bool:
        """Take robot i's states waiting (refusals counted); whether one stamped t_ns (any, when None) came."""
        r, q_max, dq_max = self.structure["dims"], self.q_max, self.dq_max
        found = False
        for ns, q, dq in self.states[i].take():
            if ns <= self.stamps[i]:
                self.stale += 1.0
                continue
            in_range = all(abs(x) <= q_max for x in q)  # NaN fails too
            if self.filters is not None and in_range:
                dq = self.filters[i].update(np.array(q), ns).tolist()
            if not (in_range and all(abs(x) <= dq_max for x in dq)):
                self.invalid += 1.0
            else:
                self.q[i * r:(i + 1) * r], self.dq[i * r:(i + 1) * r] = q, dq
                self.stamps[i] = ns
                self.received += 1.0
                self._last_valid[i] = time.monotonic()
                self._taken[i] = self.time
                found |= t_ns is None or ns == t_ns
        return found

    def _command(self, u: np.ndarray, h: float) -> np.ndarray:
        """The command vector per coordinate: the force, or the velocity reached at t + h, clamped."""
        if self._force:
            limit, v = self.f_max, u
        else:  # m ddq + c dq = u over h from the state held, u held: dq(t + h) of the exact discretization
            _, _, p21, p22, _, g2 = self.zoh.terms(h)[:6]
            limit, v = self.v_max, p21 * self.q + p22 * self.dq + g2 * u
        clamped = np.clip(v, -limit, limit)
        if np.any(clamped != v):
            self.saturated += 1.0
        return clamped

    def _send(self, v: np.ndarray, t: float) -> None:
        r, t_ns, values = self.structure["dims"], round(t * 1e9), v.tolist()
        for i, (writer, message) in enumerate(zip(self.commands, self._outgoing)):
            writer.send(message.encode(values[i * r:(i + 1) * r], t_ns))

    def advance(self, t: float, h: float) -> None:
        if self._pending_start:
            self._connect()
        if self.link_lost:  # every step's command is zero: the safe state, whatever the controller asks
            self.zero()
        else:
            self._send(self._command(self.u_r + self.u_e, h), t)
        if self._clock is not None:
            self._clock.write(list(stamp(t + h)))
            missing = self._gather(round((t + h) * 1e9), time.monotonic() + self.timeout)
            if missing:
                self.zero()
                raise RuntimeError(f"no state stamped t = {t + h:.9g} s from robot {missing[0] + 1} "
                                   f"({self._topics[missing[0]]}) within timeout = {self.timeout:g} s of wall time "
                                   f"(lockstep; {len(missing)} of {len(self.states)} robots silent): is the "
                                   "simulator running? Zero commands sent to every robot")
            return
        before = self.received
        self._gather(None, 0.0)
        if self.received - before < len(self.states):
            self.late += 1.0
        self._watch()

    def _watch(self) -> None:
        """The watchdog (free running): zero commands to all while some robot is silent for link_timeout."""
        now = time.monotonic()
        silent = now - self._last_valid >= self.link_timeout
        if silent.any() and not self.link_lost:
            self.link_lost, self._outage_start = 1.0, now
            self.outages += 1.0
            i = int(np.argmax(silent))
            self.zero()
            self.log(f"{self.instance_name}: ROS 2 link lost at t = {self.time:.6g} s: no valid state from robot "
                     f"{i + 1} ({self._topics[i]}) for {now - self._last_valid[i]:.3f} s; zero commands sent",
                     Status.warning)
        elif self.link_lost and not silent.any():
            self.link_lost = 0.0
            self.log(f"{self.instance_name}: ROS 2 link back after {now - self._outage_start:.3f} s", Status.warning)

    def zero(self) -> None:
        """Zero commands to every robot (the safe state)."""
        self._send(np.zeros_like(self.q), self.time)

    def terminate(self) -> None:
        dds = getattr(self, "link", None)
        if dds is not None:
            try:
                self.zero()  # the run's end, an error or an interrupt: every robot stops being driven
            except OSError:
                pass
            dds.close()
            self.link = None
        super().terminate()


__all__ = ["COUNTS", "RosSwarm"]
