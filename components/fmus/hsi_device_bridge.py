"""FMU source: a haptic device over UDP in the MasterArm's place (components/device.py gives the datagrams)."""
from __future__ import annotations

import math
import select
import time

import numpy as np

from components import device as link
from components import phantom_omni as omni
from components.fmus.device_common import arm_outputs, arm_parameters, check_arm, valid_state
from components.fmus.slave_base import HsiSlave as Fmi2Slave  # the pythonfmu loader finds "class X(Fmi2Slave):"
from components.fmus.slave_base import ParameterError, Status, Var, require

HELLO_RETRY_S = 0.01  # s between two HELLOs while the device has not answered the handshake


class DeviceBridge(Fmi2Slave):
    """The master arm as a real device (or `hsi-cosim device-emulator`): torques out, joint state in, over UDP.

    The first doStep opens the run's session (components/device.py: HELLO with a
    fresh nonce, the device's WELCOME, a session key from both nonces and the
    shared key), retried every HELLO_RETRY_S until it completes; every later
    datagram is bound to it. Each doStep(t, h) then sends the joint torques u_l,
    saturated element-wise at u_max (TORQUE datagram, sequence number k, time t,
    values u_l and h), and waits up to ``timeout`` for the device's STATE of that
    step (q_l, dq_l at t + h); it then holds the newest valid state. The link is
    closed to all but the device: the socket is bound to the local address facing
    the device (``local_host`` names another), datagrams from any other sender are
    refused (``foreign``), every datagram carries a keyed MAC (the key from
    ``key_file``, relative to the scenario, or $HSI_COSIM_DEVICE_KEY; required for
    a device outside loopback; ``forged`` counts MAC failures), and one of another
    session (an earlier run's, a recording) is refused as ``other_session``. A state
    is accepted only if it answers a TORQUE of the last ``window`` steps and is newer
    than the state held (else ``out_of_order``: reordered or replayed; ``future``: a
    step not yet asked for), with finite values, joint angles within [q_min, q_max]
    and speeds within dq_max (else ``invalid``). A step without a valid state is
    ``late``. When no valid state has come for ``link_timeout`` of wall time (at most
    0.09 s; no wait runs past that moment), the bridge sends zero torque at once (the
    next step's TORQUE, sent ahead), so the device has it within SAFE_STATE_S (0.1 s)
    of the last valid state; it holds its outputs and raises ``link_lost`` (one warning
    in the log) until states come back; while the link is lost a step polls the socket
    without waiting, so the loop keeps its rate; ``outages`` and ``outage_time`` count it.
    The device's own watchdog (the emulator's, examples/device_side.py's) zeroes its
    torque within its link timeout (at most 0.1 s) of the last valid TORQUE, whatever
    the host does. X_l and dX_l follow from q_l, dq_l through the kinematics (2) with
    l1, l2. The human acts on the device itself, so there is no F_l input.

    Feedthrough: none. Initial output: q_l_0, dq_l_0 and their images under f_l, J_l.
    """

    model_description = "Haptic device over UDP in place of the master arm"
    STATE = ("seq", "state", "state_time", "newest")  # and the counts, which are outputs
    # the link, its key and session, wall-clock times
    NOT_STATE = ("endpoint", "key", "host_nonce", "_last_valid", "_outage_start", "_hello_sent", "_hellos",
                 "_welcome", "_ahead")

    @classmethod
    def interface(cls, structure: dict[str, int]) -> list[Var]:
        return [
            Var("u_l", "input", "Joint control torques u_l, sent to the device saturated at u_max", "N.m", 3),
            *arm_outputs(),
            Var("age", "output", "Age of the state held: t - its time stamp", "s"),
            Var("received", "output", "Valid state datagrams accepted"),
            Var("late", "output", "Steps whose state did not arrive within the timeout"),
            Var("out_of_order", "output", "States refused as not newer than the one held, or older than the window"),
            Var("future", "output", "States refused for answering a step not yet asked for"),
            Var("invalid", "output", "States refused for non-finite or out-of-limit values"),
            Var("bad", "output", "Datagrams refused for their format (magic, version, kind or size)"),
            Var("forged", "output", "Datagrams refused for their MAC (another key, no key, or altered)"),
            Var("foreign", "output", "Datagrams refused for coming from another sender than the device"),
            Var("other_session", "output", "Datagrams refused for belonging to another session (an earlier run's, "
                "a recording) or arriving before the handshake"),
            Var("saturated", "output", "Steps whose torque was saturated at u_max"),
            Var("link_lost", "output", "1 while no valid state has come for link_timeout (zero torque sent), else 0"),
            Var("outages", "output", "Times the link was lost"),
            Var("outage_time", "output", "Wall time spent with the link lost", "s"),
            Var("device_host", "parameter", "Address of the device", type="String", start="127.0.0.1"),
            Var("device_port", "parameter", "UDP port of the device", start=float(link.DEFAULT_PORT), min=1.0),
            Var("local_host", "parameter", "Local address to bind ('': the one facing the device)", type="String",
                start=""),
            Var("local_port", "parameter", "Local UDP port (0: any free port)", start=0.0, min=0.0),
            Var("key_file", "parameter", "File holding the shared key as hex, relative to the scenario "
                "('': $HSI_COSIM_DEVICE_KEY)", type="String", start="", file=True),
            Var("timeout", "parameter", "Longest wait for a step's state (at most link_timeout)", "s", start=0.02,
                min=0.0),
            Var("link_timeout", "parameter", "Wall time without a valid state after which the link is lost and zero "
                f"torque sent (at most {link.MAX_LINK_TIMEOUT_S:g} s)", "s", start=0.05, min=0.0),
            Var("window", "parameter", "Steps back whose TORQUE a state may answer", start=10.0, min=1.0),
            *arm_parameters(),
        ]

    def configure(self) -> None:
        check_arm(self)
        for name in ("window", "device_port", "local_port"):
            value = getattr(self, name)
            require(value == math.floor(value), name, f"must be a whole number, got {value:g}")
        require(self.local_port <= 65535, "local_port", f"must be a UDP port (0 to 65535), got {self.local_port:g}")
        require(0.0 < self.link_timeout <= link.MAX_LINK_TIMEOUT_S, "link_timeout", f"must be in (0, "
                f"{link.MAX_LINK_TIMEOUT_S:g}] s: zero torque within {link.SAFE_STATE_S:g} s of the last valid state, "
                f"got {self.link_timeout:g}")
        require(self.timeout <= self.link_timeout, "timeout", f"must be at most link_timeout = {self.link_timeout:g} "
                f"s (no step waits past the moment the link is lost), got {self.timeout:g}")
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
            self.endpoint = link.Endpoint(local, device, self.key)
        except OSError as exc:
            raise ParameterError("local_host", f"cannot bind {local[0]}:{local[1]}: {exc}") from None
        self.host_nonce = link.nonce()  # this run's: a session of another run is never this one
        self._hello_sent, self._hellos, self._welcome = -math.inf, 0, b""
        self._ahead: tuple[int, float, float] | None = None  # (seq, t, h) of a zero TORQUE sent ahead at a loss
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
        self.bad, self.forged = float(refused["format"]), float(refused["forged"])
        self.foreign, self.other_session = float(refused["foreign"]), float(refused["session"])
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
        if not (np.all(np.isfinite(values)) and valid_state(self, q, dq) and math.isfinite(d.time)):
            self.invalid += 1.0
            return False
        self.state, self.state_time, self.newest = values, d.time, d.seq
        self.received += 1.0
        return True

    def _take(self, data: bytes) -> bool:
        """One datagram from the device: a STATE of the session may be held, before it a WELCOME opens it
        (refusals counted by reason, the common case tried first)."""
        ep = self.endpoint
        session = ep.session
        try:
            if session is not None:
                return self._accept(link.decode(data, link.STATE, session.key, session.id))
            d = link.decode(data, link.WELCOME, self.key, bound_to=self.host_nonce)
        except link.DatagramError as exc:
            if data != self._welcome:  # else the answer to a HELLO sent again before the first answer came
                ep.refuse(exc.reason, exc)
            return False
        ep.session = link.Session.derive(self.key, self.host_nonce, d.session)
        self._welcome = data
        return False

    def advance(self, t: float, h: float) -> None:
        u = np.clip(self.u_l, -self.u_max, self.u_max)
        if np.any(u != self.u_l):
            self.saturated += 1.0
        if self.link_lost:
            u[:] = 0.0  # the safe state: the device goes limp
        ahead, self._ahead = self._ahead, None
        sent = ahead is not None and math.isclose(ahead[1], t, abs_tol=1e-12) and ahead[2] == h
        if ahead is not None and not sent:
            self.seq += 1  # the step sent ahead is not this one (another t or h): its number is skipped
        now = time.monotonic()
        # no wait runs past the moment the link is lost, and none while it is lost: the loop keeps its rate
        deadline = now if self.link_lost else min(now + self.timeout, self._last_valid + self.link_timeout)
        ep = self.endpoint
        answered = False
        while True:
            if ep.session is None and now - self._hello_sent >= HELLO_RETRY_S:
                ep.sock.sendto(link.hello(self.key, self.host_nonce, self._hellos), ep.peer)
                self._hello_sent, self._hellos = now, self._hellos + 1
            if ep.session is not None and not sent:
                ep.send(link.TORQUE, self.seq, t, [*u.tolist(), h])
                sent = True
            for data, _ in ep.datagrams(until=deadline):
                answered |= self._take(data)
                if self.newest == self.seq:
                    break  # the step's state: what a flood queued behind it waits for the next step
            if self.newest == self.seq:
                break
            if ep.session is not None and not sent:  # the WELCOME has just come: the step's TORQUE goes now
                continue
            wait = deadline - time.monotonic()
            if wait <= 0:
                break
            if ep.session is None:  # wake to send HELLO again
                wait = min(wait, HELLO_RETRY_S)
            select.select([ep.sock], [], [], wait)
            now = time.monotonic()
        if self.newest != self.seq:
            self.late += 1.0
        if self._watch(answered) and ep.session is not None:
            # zero torque now, not at the next doStep (the host may take long to come back): the next step's
            # TORQUE, zero, goes ahead; the device applies it at once and answers it as the next step's
            ep.send(link.TORQUE, self.seq + 1, t + h, [0.0, 0.0, 0.0, h])
            self._ahead = (self.seq + 1, t + h, h)  # the seq is implied: the next one
        self.seq += 1

    def _watch(self, answered: bool) -> bool:
        """The watchdog: the link is lost after link_timeout of wall time without a valid state; whether it
        has just been lost."""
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
            why = "no valid state" if self.endpoint.session is not None else "no answer to the handshake"
            self.log(f"{self.instance_name}: device link lost at t = {self.time:.6g} s: {why} for "
                     f"{now - self._last_valid:.3f} s; sending zero torque", Status.warning)
            return True
        return False

    def terminate(self) -> None:
        ep = getattr(self, "endpoint", None)
        if ep is not None:
            if ep.session is not None:
                try:  # the run's end (h = 0): the device releases this host and goes limp
                    ep.send(link.TORQUE, self.seq, self.time, [0.0, 0.0, 0.0, 0.0])
                except OSError:
                    pass
            ep.close()
            self.endpoint = None
        super().terminate()
