"""FMU source: a haptic device over UDP in the MasterArm's place (components/device.py gives the datagrams)."""
from __future__ import annotations

import select
import socket
import time

import numpy as np

from components import phantom_omni as omni
from components.device import STATE, TORQUE, Receiver, encode
from components.fmus.slave_base import HsiSlave as Fmi2Slave  # the pythonfmu loader finds "class X(Fmi2Slave):"
from components.fmus.slave_base import ParameterError, Var, positive


class DeviceBridge(Fmi2Slave):
    """The master arm as a real device (or `hsi-cosim device-emulator`): torques out, joint state in, over UDP.

    Each doStep(t, h) sends the joint torques u_l (TORQUE datagram, sequence number
    k, time t, values u_l and h) and waits up to ``timeout`` for the device's STATE
    of that step (q_l, dq_l at t + h); it then holds the newest state received.
    A state that does not come in time is counted in ``late`` (the step holds the
    previous one); datagrams that break the format are refused and counted in
    ``bad``; older ones after a newer one in ``out_of_order``. X_l and dX_l follow
    from q_l, dq_l through the kinematics (2) with l1, l2. The human acts on the
    device itself, so there is no F_l input.

    Feedthrough: none. Initial output: q_l_0, dq_l_0 and their images under f_l, J_l.
    """

    model_description = "Haptic device over UDP in place of the master arm"
    _NOT_STATE = Fmi2Slave._NOT_STATE | {"sock", "receiver", "device"}  # the link is not state; its counts are

    @classmethod
    def interface(cls, structure: dict[str, int]) -> list[Var]:
        return [
            Var("u_l", "input", "Joint control torques u_l, sent to the device", "N.m", 3),
            Var("q_l", "output", "Joint angles q_l of the newest device state", "rad", 3),
            Var("dq_l", "output", "Joint velocities dq_l of the newest device state", "rad/s", 3),
            Var("X_l", "output", "End-effector position X_l = f_l(q_l)", "m", 3),
            Var("dX_l", "output", "End-effector velocity dX_l = J_l dq_l", "m/s", 3),
            Var("age", "output", "Age of the state held: t - its time stamp", "s"),
            Var("received", "output", "State datagrams received"),
            Var("late", "output", "Steps whose state did not arrive within the timeout"),
            Var("out_of_order", "output", "State datagrams older than one already received"),
            Var("bad", "output", "Datagrams refused (magic, version, kind or size)"),
            Var("device_host", "parameter", "Address of the device", type="String", start="127.0.0.1"),
            Var("device_port", "parameter", "UDP port of the device", start=47810.0, min=1.0),
            Var("local_port", "parameter", "Local UDP port (0: any free port)", start=0.0, min=0.0),
            Var("timeout", "parameter", "Longest wait for a step's state", "s", start=0.05, min=0.0),
            Var("l1", "parameter", "Upper-arm length (for X_l)", "m", start=25.0),
            Var("l2", "parameter", "Forearm length (for X_l)", "m", start=25.0),
            Var("q_l_0", "parameter", "Joint angles before the first state arrives", "rad", 3, start=[-0.2, 0.1, 0.2]),
            Var("dq_l_0", "parameter", "Joint velocities before the first state arrives", "rad/s", 3, start=0.0),
        ]

    def configure(self) -> None:
        positive("l1", self.l1)
        positive("l2", self.l2)
        if getattr(self, "sock", None) is not None:
            self.sock.close()
        try:
            self.sock = socket.socket(socket.AF_INET, socket.SOCK_DGRAM)
            self.sock.bind(("", int(self.local_port)))
            self.device = (socket.gethostbyname(self.device_host), int(self.device_port))
        except OSError as exc:
            raise ParameterError("device_host", f"cannot open a UDP socket to {self.device_host}:"
                                 f"{int(self.device_port)}: {exc}") from None
        self.receiver = Receiver(self.sock, STATE)
        self.seq = 0
        self.state = np.concatenate([self.q_l_0, self.dq_l_0])
        self.state_time = 0.0

    def start(self) -> None:
        self.state_time = self.time

    def compute_outputs(self) -> None:
        q, dq = self.state[:3], self.state[3:]
        self.q_l[:] = q
        self.dq_l[:] = dq
        self.X_l[:] = omni.f_l(q, self.l1, self.l2)
        self.dX_l[:] = omni.J_l(q, self.l1, self.l2) @ dq
        r = self.receiver
        self.received, self.out_of_order, self.bad = float(r.received), float(r.out_of_order), float(r.bad)
        self.age = self.time - self.state_time

    def advance(self, t: float, h: float) -> None:
        r = self.receiver
        self.sock.sendto(encode(TORQUE, self.seq, t, [*self.u_l.tolist(), h]), self.device)
        deadline = time.monotonic() + self.timeout
        while True:
            r.drain()
            if r.newest is not None and r.newest.seq >= self.seq:
                break
            wait = deadline - time.monotonic()
            if wait <= 0 or not select.select([self.sock], [], [], wait)[0]:
                self.late += 1.0
                break
        if r.newest is not None:
            self.state = np.array(r.newest.values)
            self.state_time = r.newest.time
        self.seq += 1

    def terminate(self) -> None:
        if getattr(self, "sock", None) is not None:
            self.sock.close()
            self.sock = None
        super().terminate()
