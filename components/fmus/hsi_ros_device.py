"""FMU source: a haptic device on its ROS 2 driver (Phantom Omni / Geomagic Touch) in the MasterArm's place."""
from __future__ import annotations

import math
import time

import numpy as np

from components import phantom_omni as omni
from components.fmus.device_common import arm_outputs, arm_parameters, check_arm, valid_state
from components.fmus.slave_base import HsiSlave as Fmi2Slave  # the pythonfmu loader finds "class X(Fmi2Slave):"
from components.fmus.slave_base import ParameterError, Status, Var, positive, require
from components.ros2 import haptic, link  # cyclonedds itself is imported only when a Link is made
from components.ros2.messages import CODECS, nanoseconds
from components.ros2.velocity import VelocityFilter

PEER_WAIT_S = 0.2  # how long exitInitializationMode looks for the driver when nothing has matched at all
COUNTS = {  # the link's counters, outputs
    "received": "Valid joint states accepted",
    "stale": "Joint states refused for a stamp not later than the state held",
    "invalid": "Joint states refused for missing joints, non-finite or out-of-limit values",
    "malformed": "Samples refused for their encoding",
    "saturated": "Steps whose command was clamped at u_max or f_max",
    "outages": "Times the link was lost",
}


class RosDevice(Fmi2Slave):
    """The master arm as a haptic device on its ROS 2 driver (docs/ros2.md): force out, joint states in.

    The driver (``driver``: omni_common, phantom_omni or geomagic_touch; components/ros2/
    haptic.py gives each one's conventions from its source) publishes sensor_msgs/JointState
    on ``joint_states``; the arm's joints are named waist, shoulder and elbow. A state is
    taken only if it names them, is stamped later than the state held (else ``stale``) and
    its angles q_l = OpenHaptics' (turret, thigh, shin) - q_offset lie within
    [q_min, q_max] with speeds within dq_max (else ``invalid``). The drivers send
    positions only: dq_l is then the backward difference over the stamps through a
    first-order low-pass of cutoff ``dq_cutoff`` (a driver's velocities, where sent, are
    used instead). Each doStep(t, h) sends the force F = J_l(q_l)^-T u_l in the device's
    frame (N with l1, l2 in m), u_l clamped element-wise at u_max and |F| at f_max, on
    ``force_topic`` in the driver's message and frame (OmniFeedback also carries X_l, in
    mm, as its lock point). It waits for nothing: the driver runs at its own rate (100 or
    1000 Hz) and the newest state is held (``age``: simulation time since it came). When
    no valid state has come for ``link_timeout`` of wall time, zero force is sent at once
    and at every step until states come back (``link_lost`` 1, ``outages`` counted); at
    terminate (the run's end, an error, Ctrl-C) one last zero force. The drivers hold the
    last force they were sent and have no watchdog of their own: docs/ros2.md says what
    that asks of a user. exitInitializationMode waits up to ``connect_timeout`` for the
    driver's topics and first state (PEER_WAIT_S where nothing is there at all).

    The link is on loopback only unless ``interface`` names another (unauthenticated DDS:
    a warning says so); $CYCLONEDDS_URI, if set, is used instead. X_l and dX_l follow from
    q_l, dq_l through the kinematics (2). The human acts on the device itself: no F_l input.

    Feedthrough: none. Initial output: q_l_0, dq_l_0 and their images under f_l, J_l until
    the first state.
    """

    model_description = "Haptic device on its ROS 2 driver in place of the master arm"
    STATE = ("q", "dq", "stamp", "_taken", "filter")
    NOT_STATE = ("link", "states", "force", "message", "wait", "_last_valid", "_outage_start", "_driver", "_fields")

    @classmethod
    def interface(cls, structure: dict[str, int]) -> list[Var]:
        return [
            Var("u_l", "input", "Joint control torques u_l, sent as the force J_l^-T u_l (u_l clamped at u_max, "
                "|F| at f_max)", "N.m", 3),
            *arm_outputs(),
            Var("F", "output", "Force sent to the device at the last step, in its frame", "N", 3),
            Var("age", "output", "Simulation time since the state held was taken", "s"),
            *(Var(name, "output", why) for name, why in COUNTS.items()),
            Var("link_lost", "output", "1 while no valid state has come for link_timeout (zero force sent), else 0"),
            Var("driver", "parameter", f"The driver's conventions: {', '.join(haptic.DRIVERS)}", type="String",
                start="omni_common"),
            Var("joint_states", "parameter", "Topic of the driver's sensor_msgs/JointState", type="String",
                start="phantom/joint_states"),
            Var("force_topic", "parameter", "Topic of the driver's force command", type="String",
                start="phantom/force_feedback"),
            Var("domain_id", "parameter", "DDS domain id (ROS_DOMAIN_ID)", start=0.0, min=0.0),
            Var("interface", "parameter", "Network interface ('': loopback only)", type="String", start=""),
            Var("link_timeout", "parameter", "Wall time without a valid state after which the link is lost and zero "
                "force sent", "s", start=0.05, min=0.0),
            Var("connect_timeout", "parameter", "Longest wait for the driver and its first state", "s", start=1.0,
                min=0.0),
            Var("dq_cutoff", "parameter", "Cutoff of the velocity estimate's low-pass", "Hz", start=20.0, min=0.0),
            Var("f_max", "parameter", "Largest force sent (norm): the Phantom Omni's peak force", "N", start=3.3,
                min=0.0),
            Var("q_offset", "parameter", "OpenHaptics' joint angles at the model's q_l = 0 (a calibration)", "rad", 3,
                start=0.0),
            *arm_parameters(),
        ]

    def configure(self) -> None:
        check_arm(self)
        require(self.driver in haptic.DRIVERS, "driver", f"must be one of {', '.join(haptic.DRIVERS)}, got "
                f"{self.driver!r}")
        for name in ("joint_states", "force_topic"):
            topic = getattr(self, name)
            require(bool(topic) and not any(c.isspace() for c in topic) and "{" not in topic, name,
                    f"must be a ROS 2 topic name, got {topic!r}")
        for name, why in (("domain_id", link.check_domain(self.domain_id)),
                          ("interface", link.check_interface(self.interface))):
            require(why is None, name, str(why))
        for name in ("link_timeout", "connect_timeout", "dq_cutoff", "f_max"):
            positive(name, getattr(self, name))
        self.q, self.dq = self.q_l_0.copy(), self.dq_l_0.copy()
        self.stamp = -1  # ns of the state held
        self.filter = VelocityFilter(self.dq_cutoff, self.dq_l_0)
        if getattr(self, "link", None) is not None:
            self.link.close()
        try:
            self.link = link.Link(int(self.domain_id), self.interface, lambda s: self.log(s, Status.warning))
        except ImportError as exc:
            raise ParameterError("driver", f"the ROS 2 bridge needs the Python package cyclonedds (pip install "
                                 f"'hsi-cosim[ros]'): {exc}") from None
        driver = self._driver = haptic.DRIVERS[self.driver]
        index = CODECS[haptic.JOINT_STATE].index  # where a JointState's fields are, once
        self._fields = (index["header.stamp.sec"], index["name"], index["position"], index["velocity"])
        self.message = haptic.ForceMessage(driver)
        self.force = self.link.writer(self.force_topic, driver.force_type)
        self.states = self.link.reader(self.joint_states, haptic.JOINT_STATE)
        self.wait = self.link.waitset([self.states])
        self._last_valid = time.monotonic()
        self._taken = self.time
        self._outage_start = 0.0

    def start(self) -> None:
        matched = self.link.matched(self.connect_timeout, alone=PEER_WAIT_S)
        self._taken = self.time
        deadline = time.monotonic() + (self.connect_timeout if matched else 0.0)
        while not self._take() and time.monotonic() < deadline:
            self.wait(deadline - time.monotonic())
        if self.stamp < 0:  # the safe state until the driver has spoken
            self._last_valid = -math.inf  # never valid: no step may call the link back before a state
            self.link_lost, self.outages = 1.0, self.outages + 1.0
            self._send(np.zeros(3))
            self.log(f"{self.instance_name}: no joint state on {self.joint_states} within connect_timeout = "
                     f"{self.connect_timeout:g} s; holding q_l_0, zero force until the device sends one",
                     Status.warning)

    def compute_outputs(self) -> None:
        self.q_l[:] = self.q
        self.dq_l[:] = self.dq
        self.X_l[:] = omni.f_l(self.q, self.l1, self.l2)
        self.dX_l[:] = omni.J_l(self.q, self.l1, self.l2) @ self.dq
        self.age = self.time - self._taken
        self.malformed = float(self.states.malformed)

    def _take(self) -> bool:
        """Take the joint states waiting, in order (refusals counted); whether one was valid."""
        stamp_at, names, positions, velocities = self._fields
        driver = self._driver
        taken = False
        for values in self.states.take(64):
            ns = nanoseconds(values[stamp_at], values[stamp_at + 1])
            joints = haptic.joints_from_state(driver, values[names], values[positions])
            if ns <= self.stamp:
                self.stale += 1.0
                continue
            if joints is None:
                self.invalid += 1.0
                continue
            q = joints - self.q_offset
            if not valid_state(self, q, np.zeros(3)):  # NaN fails too, before the filter sees it
                self.invalid += 1.0
                continue
            rates = haptic.joints_from_state(driver, values[names], values[velocities])
            dq = self.filter.update(q, ns) if rates is None else rates
            if not valid_state(self, q, dq):
                self.invalid += 1.0
                continue
            self.q, self.dq, self.stamp = q, dq.copy(), ns
            self.received += 1.0
            self._taken = self.time
            taken = True
        if taken:
            self._last_valid = time.monotonic()
        return taken

    def _send(self, F: np.ndarray) -> None:
        self.F[:] = F
        X = omni.f_l(self.q, self.l1, self.l2)
        self.force.send(self.message.encode(F, X, time.time_ns()))

    def advance(self, t: float, h: float) -> None:
        self._take()
        self._watch()
        if self.link_lost:  # the safe state: the device goes limp, whatever the controller asks
            self._send(np.zeros(3))
            return
        u = np.clip(self.u_l, -self.u_max, self.u_max)
        F, clamped = haptic.clamp_norm(haptic.joint_force(omni.J_l(self.q, self.l1, self.l2), u), self.f_max)
        if clamped or np.any(u != self.u_l):
            self.saturated += 1.0
        self._send(F)

    def _watch(self) -> None:
        """The watchdog: zero force while no valid state has come for link_timeout."""
        now = time.monotonic()
        silent = now - self._last_valid >= self.link_timeout
        if silent and not self.link_lost:
            self.link_lost, self._outage_start = 1.0, now
            self.outages += 1.0
            self.log(f"{self.instance_name}: ROS 2 device link lost at t = {self.time:.6g} s: no valid joint state "
                     f"on {self.joint_states} for {now - self._last_valid:.3f} s; sending zero force", Status.warning)
        elif self.link_lost and not silent:
            self.link_lost = 0.0
            self.log(f"{self.instance_name}: ROS 2 device link back after {now - self._outage_start:.3f} s",
                     Status.warning)

    def terminate(self) -> None:
        dds = getattr(self, "link", None)
        if dds is not None:
            try:
                self._send(np.zeros(3))  # the run's end, an error or an interrupt: the device goes limp
            except OSError:
                pass
            dds.close()
            self.link = None
        super().terminate()


__all__ = ["COUNTS", "RosDevice"]
