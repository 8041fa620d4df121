"""FMU source: a haptic device over UDP in the MasterArm's place (components/device.py gives the datagrams)."""
from __future__ import annotations

import math
import select
import time

import numpy as np

from components import device as link
from components import phantom_omni as omni
from components.fmus.slave_base import HsiSlave as Fmi2Slave  # the pythonfmu loader finds "class X(Fmi2Slave):"
from components.fmus.slave_base import ParameterError, Status, Var, positive, require

# The Phantom Omni's limits (docs/model.md, "The device link"): peak force 3.3 N through the Jacobian with
# links of 0.134 m; joint ranges as an envelope about the model's home pose; a hand's speed.
U_MAX = [0.88, 0.44, 0.44]
Q_MIN, Q_MAX = [-0.98, -1.75, -2.06], [0.98, 1.75, 2.06]
DQ_MAX = 20.0


class DeviceBridge(Fmi2Slave):
    """The master arm as a real device (or `hsi-cosim device-emulator`): torques out, joint state in, over UDP.

    Each doStep(t, h) sends the joint torques u_l, saturated element-wise at u_max
    (TORQUE datagram, sequence number k, time t, values u_l and h), and waits up to
    ``timeout`` for the device's STATE of that step (q_l, dq_l at t + h); it then
    holds the newest valid state. The link is closed to all but the device: the
    socket is bound to the local address facing the device (``local_host`` names
    another), datagrams from any other sender are refused (``foreign``), and every
    datagram carries a keyed MAC (the key from ``key_file`` or $HSI_COSIM_DEVICE_KEY;
    required for a device outside loopback; ``forged`` counts MAC failures). A state
    is accepted only if it answers a TORQUE of the last ``window`` steps and is newer
    than the state held (else ``out_of_order``: reordered or replayed; ``future``: a
    step not yet asked for), with finite values, joint angles within [q_min, q_max]
    and speeds within dq_max (else ``invalid``). A step without a valid state is
    ``late``. When no valid state has come for ``link_timeout`` of wall time, the
    bridge sends zero torque, holds its outputs and raises ``link_lost`` (one warning
    in the log) until states come back; ``outages`` and ``outage_time`` count it.
    X_l and dX_l follow from q_l, dq_l through the kinematics (2) with l1, l2. The
    human acts on the device itself, so there is no F_l input.

    Feedthrough: none. Initial output: q_l_0, dq_l_0 and their images under f_l, J_l.
    """

    model_description = "Haptic device over UDP in place of the master arm"
    STATE = ("seq", "state", "state_time", "newest")  # and the counts, which are outputs
    NOT_STATE = ("endpoint", "key", "_last_valid", "_outage_start")  # the link, its key, wall-clock times

    @classmethod
    def interface(cls, structure: dict[str, int]) -> list[Var]:
        return [
            Var("u_l", "input", "Joint control torques u_l, sent to the device saturated at u_max", "N.m", 3),
            Var("q_l", "output", "Joint angles q_l of the newest device state", "rad", 3),
            Var("dq_l", "output", "Joint velocities dq_l of the newest device state", "rad/s", 3),
            Var("X_l", "output", "End-effector position X_l = f_l(q_l)", "m", 3),
            Var("dX_l", "output", "End-effector velocity dX_l = J_l dq_l", "m/s", 3),
            Var("age", "output", "Age of the state held: t - its time stamp", "s"),
            Var("received", "output", "Valid state datagrams accepted"),
            Var("late", "output", "Steps whose state did not arrive within the timeout"),
            Var("out_of_order", "output", "States refused as not newer than the one held, or older than the window"),
            Var("future", "output", "States refused for answering a step not yet asked for"),
            Var("invalid", "output", "States refused for non-finite or out-of-limit values"),
            Var("bad", "output", "Datagrams refused for their format (magic, version, kind or size)"),
            Var("forged", "output", "Datagrams refused for their MAC (another key, no key, or altered)"),
            Var("foreign", "output", "Datagrams refused for coming from another sender than the device"),
            Var("saturated", "output", "Steps whose torque was saturated at u_max"),
            Var("link_lost", "output", "1 while no valid state has come for link_timeout (zero torque sent), else 0"),
            Var("outages", "output", "Times the link was lost"),
            Var("outage_time", "output", "Wall time spent with the link lost", "s"),
            Var("device_host", "parameter", "Address of the device", type="String", start="127.0.0.1"),
            Var("device_port", "parameter", "UDP port of the device", start=float(link.DEFAULT_PORT), min=1.0),
            Var("local_host", "parameter", "Local address to bind ('': the one facing the device)", type="String",
                start=""),
            Var("local_port", "parameter", "Local UDP port (0: any free port)", start=0.0, min=0.0),
            Var("key_file", "parameter", "File holding the shared key as hex ('': $HSI_COSIM_DEVICE_KEY)",
                type="String", start=""),
            Var("timeout", "parameter", "Longest wait for a step's state", "s", start=0.05, min=0.0),
            Var("link_timeout", "parameter", "Wall time without a valid state after which the link is lost", "s",
                start=0.1, min=0.0),
            Var("window", "parameter", "Steps back whose TORQUE a state may answer", start=10.0, min=1.0),
            Var("u_max", "parameter", "Torque limit per joint", "N.m", 3, start=U_MAX, min=0.0),
            Var("q_min", "parameter", "Lowest joint angles a state may report", "rad", 3, start=Q_MIN),
            Var("q_max", "parameter", "Highest joint angles a state may report", "rad", 3, start=Q_MAX),
            Var("dq_max", "parameter", "Highest joint speed a state may report", "rad/s", start=DQ_MAX, min=0.0),
            Var("l1", "parameter", "Upper-arm length (for X_l)", "m", start=25.0),
            Var("l2", "parameter", "Forearm length (for X_l)", "m", start=25.0),
            Var("q_l_0", "parameter", "Joint angles before the first state arrives", "rad", 3, start=[-0.2, 0.1, 0.2]),
            Var("dq_l_0", "parameter", "Joint velocities before the first state arrives", "rad/s", 3, start=0.0),
        ]

    def configure(self) -> None:
        positive("l1", self.l1)
        positive("l2", self.l2)
        require(bool(np.all(self.q_min < self.q_max)), "q_min", "must be below q_max in every joint")
        require(self.window == math.floor(self.window), "window", f"must be a whole number, got {self.window:g}")
        if getattr(self, "endpoint", None) is not None:
            self.endpoint.close()
        try:
            device = link.resolve(self.device_host, int(self.device_port))
        except ValueError as exc:
            raise ParameterError("device_port" if "port" in str(exc) else "device_host", str(exc)) from None
        try:
            self.key = link.load_key(self.key_file)
        except ValueError as exc:
            raise ParameterError("key_file", str(exc)) from None
        if self.key is None and not link.is_loopback(device[0]):
            raise ParameterError("key_file", f"the device {device[0]} is outside loopback: a link there needs the "
                                 f"shared key (key_file or ${link.KEY_VARIABLE})")
        if self.key is None:
            self.log(f"{self.instance_name}: no device key; the loopback link is unauthenticated", Status.warning)
        local = (self.local_host or link.facing_address(device), int(self.local_port))
        try:
            self.endpoint = link.Endpoint(local, device, link.STATE, self.key)
        except OSError as exc:
            raise ParameterError("local_host", f"cannot bind {local[0]}:{local[1]}: {exc}") from None
        self.seq = 0
        self.state = np.concatenate([self.q_l_0, self.dq_l_0])
        self.state_time = 0.0
        self.newest = -1  # the sequence number of the state held
        self._last_valid = time.monotonic()
        self._outage_start = 0.0

    def start(self) -> None:
        self.state_time = self.time
        self._last_valid = time.monotonic()

    def compute_outputs(self) -> None:
        q, dq = self.state[:3], self.state[3:]
        self.q_l[:] = q
        self.dq_l[:] = dq
        self.X_l[:] = omni.f_l(q, self.l1, self.l2)
        self.dX_l[:] = omni.J_l(q, self.l1, self.l2) @ dq
        refused = self.endpoint.refused
        self.bad, self.forged, self.foreign = float(refused["format"]), float(refused["forged"]), \
            float(refused["foreign"])
        self.age = self.time - self.state_time

    def _accept(self, d: link.Datagram) -> bool:
        """Whether a decoded state from the device is one to hold (else counted by reason)."""
        if d.seq > self.seq:
            self.future += 1.0
            return False
        if d.seq <= self.newest or d.seq <= self.seq - self.window:
            self.out_of_order += 1.0
            return False
        values = np.array(d.values)
        q, dq = values[:3], values[3:]
        if not (np.all(np.isfinite(values)) and np.all(q >= self.q_min) and np.all(q <= self.q_max)
                and np.all(np.abs(dq) <= self.dq_max) and math.isfinite(d.time)):
            self.invalid += 1.0
            return False
        self.state, self.state_time, self.newest = values, d.time, d.seq
        self.received += 1.0
        return True

    def advance(self, t: float, h: float) -> None:
        u = np.clip(self.u_l, -self.u_max, self.u_max)
        if np.any(u != self.u_l):
            self.saturated += 1.0
        if self.link_lost:
            u[:] = 0.0  # the safe state: the device goes limp
        self.endpoint.send(link.TORQUE, self.seq, t, [*u.tolist(), h])
        deadline = time.monotonic() + self.timeout
        answered = False
        while True:
            answered |= any([self._accept(d) for d, _ in self.endpoint.receive()])
            if self.newest == self.seq:
                break
            wait = deadline - time.monotonic()
            if wait <= 0 or not select.select([self.endpoint.sock], [], [], wait)[0]:
                break
        if self.newest != self.seq:
            self.late += 1.0
        self._watch(answered)
        self.seq += 1

    def _watch(self, answered: bool) -> None:
        """The watchdog: the link is lost after link_timeout of wall time without a valid state."""
        now = time.monotonic()
        if answered:
            self._last_valid = now
            if self.link_lost:
                self.link_lost = 0.0
                self.outage_time += now - self._outage_start
                self.log(f"{self.instance_name}: device link back after {now - self._outage_start:.3f} s",
                         Status.warning)
        elif not self.link_lost and now - self._last_valid >= self.link_timeout:
            self.link_lost, self._outage_start = 1.0, now
            self.outages += 1.0
            self.log(f"{self.instance_name}: device link lost at t = {self.time:.6g} s: no valid state for "
                     f"{now - self._last_valid:.3f} s; sending zero torque", Status.warning)

    def terminate(self) -> None:
        if getattr(self, "endpoint", None) is not None:
            try:  # the run's end (h = 0): the device releases this host and goes limp
                self.endpoint.send(link.TORQUE, self.seq, self.time, [0.0, 0.0, 0.0, 0.0])
            except OSError:
                pass
            self.endpoint.close()
            self.endpoint = None
        super().terminate()
