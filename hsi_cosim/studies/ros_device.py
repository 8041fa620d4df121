"""``hsi-cosim device-emulator --ros``: the master arm and its scripted human as a haptic device on a ROS 2
driver's topics (components/ros2/haptic.py, docs/ros2.md).

It plays the driver: it publishes sensor_msgs/JointState on ``joint_states`` at ``rate`` Hz of wall time
(positions only, waist, shoulder and elbow by the driver's mapping, the gimbal at zero; stamped with the
wall clock, as a driver stamps with its node's time) and takes the force to display from ``force_topic``
in the driver's message and frame. The arm is the scenario's MasterArm with its HumanOperator
(emulator.EmulatedArm), advanced in wall time by one period per message under the joint torques
u_l = J_l^T F of the newest force, clamped at u_max. A run starts at the first force after the device
was idle (a zero force, a host's safe state, starts none): the arm from its initial state, the human's
schedule from t = 0; after IDLE_S without a force the run is over, and the arm waits at its initial state
for the next. When no force has come for
``link_timeout`` the emulated device goes limp (zero force; a real driver holds the last force it was
sent, which is why the bridge sends zero force itself when it loses the device).
"""
from __future__ import annotations

import math
import threading
import time
from collections.abc import Callable

import numpy as np

from components import phantom_omni as omni
from components.ros2 import haptic, link
from hsi_cosim.errors import InputError
from hsi_cosim.scenario.loader import Scenario
from hsi_cosim.studies.emulator import EmulatedArm, torque_limit

IDLE_S = 1.0  # wall time without a force after which a run is over (the next force starts another)


class RosDeviceEmulator:
    """The device of ``sc``'s master_arm and human roles on ROS 2 topics; ``serve`` runs until stopped."""

    def __init__(self, sc: Scenario, driver: str = "omni_common", joint_states: str = "phantom/joint_states",
                 force_topic: str = "phantom/force_feedback", domain_id: int = 0, rate: float = 1000.0,
                 u_max: list[float] | None = None, link_timeout: float = 0.1,
                 warn: Callable[[str], None] = print) -> None:
        self.arm = EmulatedArm(sc)
        if driver not in haptic.DRIVERS:
            raise InputError("--driver", driver, f"one of {', '.join(haptic.DRIVERS)}")
        if (why := link.check_domain(domain_id)) is not None:
            raise InputError("--domain-id", str(domain_id), why)
        if not (math.isfinite(rate) and 0.0 < rate <= 10000.0):
            raise InputError("--rate", str(rate), "a rate in Hz in (0, 10000]")
        if not 0.0 < link_timeout <= 1.0:
            raise InputError("--link-timeout", str(link_timeout), "seconds in (0, 1]")
        self.u_max = torque_limit(u_max)
        self.driver, self.rate, self.link_timeout = haptic.DRIVERS[driver], rate, link_timeout
        self.link = link.Link(domain_id, "", warn)
        self.states = self.link.writer(joint_states, haptic.JOINT_STATE)
        self.forces = self.link.reader(force_topic, self.driver.force_type)
        self._force = haptic.ForceMessage(self.driver)
        self._codec = self.states.codec
        self._names = [*haptic.JOINTS, *haptic.GIMBAL]
        self.u = np.zeros(3)  # the joint torques held
        self.steps = self.runs = self.saturated = self.invalid = self.outages = 0
        self.t = 0.0  # the run's time: the human's schedule
        self.running = self.limp = False
        self._last_force = -math.inf
        self.stopped = threading.Event()

    def _take_forces(self) -> None:
        got = self.forces.take(64)
        if not got:
            return
        F = self._force.decode(got[-1])  # the newest: what a driver displays
        now = time.monotonic()
        if not self.running and np.any(F != 0.0):  # a new run: the arm from its start (a zero force, a host's
            self.arm.x, self.t, self.running = self.arm.x0.copy(), 0.0, True  # safe state, starts none)
            self.runs += 1
        self._last_force, self.limp = now, False
        q = self.arm.x[:3]
        u = omni.J_l(q, self.arm.l1, self.arm.l2).T @ F
        if not np.all(np.isfinite(u)):
            self.invalid += 1
            u = np.zeros(3)
        clamped = np.clip(u, -self.u_max, self.u_max)
        self.saturated += bool(np.any(clamped != u))
        self.u = clamped

    def tick(self, h: float) -> None:
        """One period: the newest force taken, the arm advanced by h (while a run is on), its state published."""
        self._take_forces()
        if self.running:
            silent = time.monotonic() - self._last_force
            if silent >= IDLE_S:
                self.running, self.arm.x = False, self.arm.x0.copy()
            elif silent >= self.link_timeout and not self.limp:
                self.limp, self.outages = True, self.outages + 1
        if self.running:
            self.arm.step(np.zeros(3) if self.limp else self.u, self.t, h)
            self.t += h
            self.steps += 1
        self.publish()

    def publish(self) -> None:
        positions = haptic.state_from_joints(self.driver, self.arm.x[:3])
        values = self._codec.values(name=self._names, position=positions)
        values[0], values[1] = divmod(time.time_ns(), 1_000_000_000)
        self.states.write(values)

    def serve(self, stop: Callable[[], bool] | None = None) -> None:
        """Publish at ``rate`` until ``stopped`` is set (or ``stop()`` says so)."""
        period = 1.0 / self.rate
        start, k = time.monotonic(), 0
        while not (self.stopped.is_set() or (stop and stop())):
            k += 1
            self.tick(period)
            left = start + k * period - time.monotonic()
            if left > 0:
                self.stopped.wait(left)
            elif left < -0.1:  # fell behind (a stall): catch up from now, not in a burst
                start, k = time.monotonic(), 0

    def close(self) -> None:
        self.stopped.set()
        self.link.close()
