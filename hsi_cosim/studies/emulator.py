"""``hsi-cosim device-emulator``: the master arm and a scripted human as a UDP device (components/device.py).

It answers each TORQUE datagram (u_l held over the step h from t) with the STATE at
t + h: the human's force F_l is computed from the arm's state at t (the scenario's
HumanOperator: its K, B and schedule), and the arm (1)-(2) integrated over h with
u_l and F_l held, by RK4 sub-steps no longer than the scenario's h_max, exactly as
the MasterArm FMU does. So the DeviceBridge in lockstep with the emulator is the
MasterArm with its HumanOperator, and a bridge of one's own can be checked
against it. ``loss`` drops replies; ``reorder`` holds a reply back until after
the next one. The arm's and the human's parameters come from a scenario's
master_arm and human roles.
"""
from __future__ import annotations

import math
import socket
import threading
from collections.abc import Callable

import numpy as np

from components import phantom_omni as omni
from components.device import STATE, TORQUE, DatagramError, decode, encode
from components.integrators import rk4_integrate
from hsi_cosim.errors import InputError
from hsi_cosim.paper.system import PaperSystem
from hsi_cosim.scenario.loader import Scenario


class DeviceEmulator:
    """A UDP server on 127.0.0.1 (``port`` 0: any free port, then in ``self.port``)."""

    def __init__(self, sc: Scenario, port: int = 0, loss: float = 0.0, reorder: float = 0.0, seed: int = 0) -> None:
        system = PaperSystem.from_scenario(sc)
        if system is None or system.arm is None:
            raise InputError(sc.source, "analysis.master_arm", "the emulator needs a MasterArm instance in that role")
        for name, p in (("--loss", loss), ("--reorder", reorder)):
            if not 0.0 <= p <= 1.0:
                raise InputError(name, str(p), "a probability must be in [0, 1]")
        arm = system.arm
        self.theta, self.l1, self.l2 = arm.theta_l, arm.parameters.l1, arm.parameters.l2
        self.h_max = float(sc.parameter(system.roles["master_arm"], "h_max"))
        self.human = system.human
        self.x = np.concatenate([arm.q_l_0, arm.dq_l_0])
        self.loss, self.reorder = loss, reorder
        self.rng = np.random.default_rng(seed)
        self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
        self.sock.bind(("127.0.0.1", port))
        self.sock.settimeout(0.1)
        self.port = self.sock.getsockname()[1]
        self.steps = self.bad = self.dropped = self.held_back = 0
        self._held: tuple[bytes, tuple] | None = None
        self.stopped = threading.Event()

    def step(self, u: np.ndarray, t: float, h: float) -> np.ndarray:
        """The state at t + h from the present one, as the MasterArm FMU with its HumanOperator computes it."""
        q, dq = self.x[:3], self.x[3:]
        X, dX = omni.f_l(q, self.l1, self.l2), omni.J_l(q, self.l1, self.l2) @ dq
        F = self.human.force(t, X, dX) if self.human is not None else np.zeros(3)
        th, l1, l2 = self.theta, self.l1, self.l2
        self.x = rk4_integrate(lambda _t, x: omni.state_derivative(x, u, F, th, l1, l2), t, self.x, h, self.h_max)
        if not np.all(np.isfinite(self.x)):
            raise FloatingPointError(f"non-finite arm state at t = {t + h:.6g}")
        return self.x

    def handle(self, data: bytes, addr: tuple) -> None:
        try:
            d = decode(data, TORQUE)
        except DatagramError:
            self.bad += 1
            return
        u, h = np.array(d.values[:3]), d.values[3]
        if not (math.isfinite(h) and h > 0 and np.all(np.isfinite(u))):
            self.bad += 1
            return
        reply = encode(STATE, d.seq, d.time + h, self.step(u, d.time, h).tolist())
        self.steps += 1
        if self.loss and self.rng.random() < self.loss:
            self.dropped += 1
            return
        if self.reorder and self._held is None and self.rng.random() < self.reorder:
            self._held = (reply, addr)  # sent after the next reply: it arrives out of order
            self.held_back += 1
            return
        self.sock.sendto(reply, addr)
        if self._held is not None:
            self.sock.sendto(*self._held)
            self._held = None

    def serve(self, stop: Callable[[], bool] | None = None) -> None:
        """Answer datagrams until ``stopped`` is set (or ``stop()`` says so)."""
        while not self.stopped.is_set() and not (stop and stop()):
            try:
                data, addr = self.sock.recvfrom(65536)
            except TimeoutError:
                continue
            except OSError:
                return
            self.handle(data, addr)

    def close(self) -> None:
        self.stopped.set()
        self.sock.close()
