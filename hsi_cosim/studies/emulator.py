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

It checks what it is sent as the bridge does. A host is served only through the
handshake: a HELLO under the shared key is answered with a WELCOME (a HELLO whose
nonce a finished session used is a replay, refused as ``session``), and the first
TORQUE under that session's key makes its sender the host, ends the session before
it and starts the arm from the scenario's initial state. Then only the host's
TORQUEs of that session are taken, each with a sequence number above the last
(else ``stale``: replayed or reordered), torques saturated at ``u_max``, steps h in
(0, H_LIMIT]; a TORQUE with h = 0 ends the session. When no valid TORQUE has come
for ``link_timeout`` (at most 0.1 s), it applies zero torque: the arm goes limp
until torques come back (an emulated arm moves only when stepped, so the outage is
counted, and the torque held is zero).
"""
from __future__ import annotations

import math
import threading
import time
from collections import OrderedDict
from collections.abc import Callable

import numpy as np

from components import device as link
from components import phantom_omni as omni
from components.fmus.device_common import U_MAX
from components.integrators import rk4_integrate
from hsi_cosim.errors import InputError
from hsi_cosim.paper.system import PaperSystem
from hsi_cosim.scenario.loader import Scenario

H_LIMIT = 1.0  # the longest step a TORQUE may ask for (s): more is no haptic loop, and would stall the server
REFUSALS = (*link.REFUSALS, "stale", "step", "diverged")


class Foreign(link.DatagramError):
    reason = "foreign"


class Stale(link.DatagramError):
    reason = "stale"


PENDING = 8  # handshakes answered and not yet completed that are kept (the oldest is dropped)
POLL_S = 0.05  # the longest wait for a datagram: how often a stop is looked for
USED = 4096  # host nonces of sessions kept, so that a HELLO recorded in one of them is refused


class EmulatedArm:
    """The master arm (1)-(2) and its scripted human of a scenario's master_arm and human roles, stepped as the
    MasterArm FMU steps them (RK4 sub-steps no longer than its h_max)."""

    def __init__(self, sc: Scenario) -> None:
        system = PaperSystem.from_scenario(sc)
        if system is None or system.arm is None or system.human is None:
            fmu = sc.fmu_types.get(dict(sc.analysis).get("master_arm", ""), "none")
            raise InputError(sc.source, "analysis.master_arm", f"master_arm is {fmu}; the emulator plays a MasterArm "
                             "and its HumanOperator: give the scenario the device stands in for "
                             "(scenarios/paper.json)")
        arm = system.arm
        self.theta, self.l1, self.l2 = arm.theta_l, arm.parameters.l1, arm.parameters.l2
        self.x0 = np.concatenate([arm.q_l_0, arm.dq_l_0])
        self.h_max = float(sc.parameter(system.roles["master_arm"], "h_max"))
        self.human = system.human
        self.x = self.x0.copy()

    def step(self, u: np.ndarray, t: float, h: float) -> np.ndarray:
        """The state at t + h from the present one, as the MasterArm FMU with its HumanOperator computes it."""
        q, dq = self.x[:3], self.x[3:]
        X, dX = omni.f_l(q, self.l1, self.l2), omni.J_l(q, self.l1, self.l2) @ dq
        F = self.human.force(t, X, dX)
        th, l1, l2 = self.theta, self.l1, self.l2
        x = rk4_integrate(lambda _t, x: omni.state_derivative(x, u, F, th, l1, l2), t, self.x, h, self.h_max)
        if not np.all(np.isfinite(x)):
            raise FloatingPointError(f"non-finite arm state at t = {t + h:.6g}")
        self.x = x
        return x


def torque_limit(u_max: list[float] | None) -> np.ndarray:
    """The emulators' torque limit: the given one, or the Phantom Omni's (InputError for another shape)."""
    limit = np.array(U_MAX if u_max is None else u_max, dtype=float)
    if limit.shape != (3,) or not np.all(np.isfinite(limit)) or np.any(limit < 0):
        raise InputError("--u-max", ",".join(map(str, np.ravel(limit))), "three finite torques >= 0")
    return limit


class DeviceEmulator:
    """A UDP server on ``host`` (loopback by default; ``port`` 0: any free port, then in ``self.port``)."""

    def __init__(self, sc: Scenario, port: int = 0, loss: float = 0.0, reorder: float = 0.0, seed: int = 0,
                 host: str = "127.0.0.1", key: bytes | None = None, u_max: list[float] | None = None,
                 link_timeout: float = 0.1) -> None:
        self.arm = EmulatedArm(sc)
        for name, p in (("--loss", loss), ("--reorder", reorder)):
            if not 0.0 <= p <= 1.0:
                raise InputError(name, str(p), "a probability must be in [0, 1]")
        if not 0.0 < link_timeout <= link.SAFE_STATE_S:
            raise InputError("--link-timeout", str(link_timeout), f"seconds in (0, {link.SAFE_STATE_S:g}]: zero torque "
                             f"within {link.SAFE_STATE_S:g} s of the last valid torque")
        if not 0 <= seed < 2**63:
            raise InputError("--seed", str(seed), "a whole number >= 0")
        self.u_max = torque_limit(u_max)
        try:
            address = link.resolve(host, 1)[0]
        except ValueError as exc:
            raise InputError("--host", host[:60], str(exc)) from None
        if key is None and not link.is_loopback(address):
            raise InputError("--host", host, f"outside loopback the link needs a key (${link.KEY_VARIABLE} or "
                             "--key-file)")
        self.loss, self.reorder, self.link_timeout = loss, reorder, link_timeout
        self.rng = np.random.default_rng(seed)
        self.endpoint = link.Endpoint((address, port), None, key)
        self.port = self.endpoint.port
        self.refused = self.endpoint.refused
        self.refused.update({r: 0 for r in REFUSALS if r not in self.refused})
        self.steps = self.dropped = self.held_back = self.saturated = self.runs = self.outages = 0
        self._held: tuple[bytes, tuple] | None = None
        self._last_valid = -math.inf
        self._last_seq = -1
        self._pending: OrderedDict[bytes, tuple[link.Session, bytes]] = OrderedDict()  # by host nonce
        self._used: OrderedDict[bytes, None] = OrderedDict()
        self.limp = False
        self.stopped = threading.Event()

    @property
    def bad(self) -> int:
        """Datagrams refused, for whatever reason."""
        return sum(self.refused.values())

    def _hello(self, data: bytes, sender: tuple) -> None:
        """Answer a HELLO under the key with a WELCOME (the same one to a HELLO sent again)."""
        d = link.decode(data, link.HELLO, self.endpoint.key)
        host_nonce = d.session
        if host_nonce in self._used:
            raise link.OtherSession("a HELLO of a session already held: a replay")
        if host_nonce not in self._pending:
            device_nonce = link.nonce()
            self._pending[host_nonce] = (link.Session.derive(self.endpoint.key, host_nonce, device_nonce),
                                         link.welcome(self.endpoint.key, host_nonce, device_nonce))
            while len(self._pending) > PENDING:
                self._pending.popitem(last=False)
        self.endpoint.sock.sendto(self._pending[host_nonce][1], sender)

    def _session_of(self, data: bytes, sender: tuple) -> link.Datagram:
        """A TORQUE of the session held, or the first of one whose handshake was answered (which its sender
        then holds); DatagramError for anything else."""
        ep = self.endpoint
        sid = data[20:36]
        if ep.session is not None and sid == ep.session.id:
            if sender != ep.peer:
                raise Foreign(f"a datagram from {sender[0]}:{sender[1]}, not the host")
            d = link.decode(data, link.TORQUE, ep.session.key, sid)
            if d.seq <= self._last_seq:
                raise Stale(f"sequence number {d.seq} not above {self._last_seq}: replayed or reordered")
            return d
        host_nonce = next((n for n, (s, _) in self._pending.items() if s.id == sid), None)
        if host_nonce is None:
            raise link.OtherSession("a datagram of no session answered here (another run's, or a recording)")
        session = self._pending[host_nonce][0]
        d = link.decode(data, link.TORQUE, session.key, sid)
        del self._pending[host_nonce]  # the handshake is complete: its sender is the host, from the initial state
        self._used[host_nonce] = None
        while len(self._used) > USED:
            self._used.popitem(last=False)
        ep.session, self._last_seq = session, -1
        ep.pin(sender)
        self.arm.x = self.arm.x0.copy()
        self.runs += 1
        return d

    def handle(self, data: bytes, sender: tuple) -> None:
        """Answer one datagram: a HELLO, or a TORQUE (refusals counted by reason)."""
        ep = self.endpoint
        try:
            kind = link.kind_of(data)
            if kind == link.HELLO:
                self._hello(data, sender)
                return
            if kind != link.TORQUE:
                raise link.DatagramError(f"kind {kind} is not for the device")
            d = self._session_of(data, sender)
        except link.DatagramError as exc:
            ep.refuse(exc.reason, str(exc))
            return
        u, h = np.array(d.values[:3]), d.values[3]
        self._last_seq = d.seq
        if h == 0.0:  # the host's run ended: its session too, and the arm goes limp
            ep.session, self.limp = None, True
            ep.pin(None)
            return
        if not (math.isfinite(h) and 0.0 < h <= H_LIMIT and math.isfinite(d.time) and not np.any(np.isnan(u))):
            ep.refuse("step", f"a step h = {h!r} at t = {d.time!r}, or NaN torques")
            return
        clamped = np.clip(u, -self.u_max, self.u_max)
        self.saturated += bool(np.any(clamped != u))
        try:
            state = self.arm.step(clamped, d.time, h)
        except FloatingPointError as exc:
            ep.refuse("diverged", str(exc))
            return
        self._last_valid, self.limp = time.monotonic(), False
        reply = link.encode(link.STATE, d.seq, d.time + h, state.tolist(), ep.session)
        self.steps += 1
        if self.loss and self.rng.random() < self.loss:
            self.dropped += 1
            return
        if self.reorder and self._held is None and self.rng.random() < self.reorder:
            self._held = (reply, sender)  # sent after the next reply: it arrives out of order
            self.held_back += 1
            return
        ep.sock.sendto(reply, sender)
        if self._held is not None:
            ep.sock.sendto(*self._held)
            self._held = None

    def _watch(self) -> None:
        if not self.limp and self.endpoint.session is not None and \
                time.monotonic() - self._last_valid >= self.link_timeout:
            self.limp = True  # zero torque until the host's torques come back
            self.outages += 1

    def serve(self, stop: Callable[[], bool] | None = None) -> None:
        """Answer datagrams until ``stopped`` is set (or ``stop()`` says so)."""
        sock = self.endpoint.sock
        while not self.stopped.is_set() and not (stop and stop()):
            left = self._last_valid + self.link_timeout - time.monotonic()
            # no wait outlasts the watchdog's deadline, whatever arrives meanwhile
            sock.settimeout(POLL_S if self.limp or self.endpoint.session is None else min(POLL_S, max(1e-4, left)))
            try:
                data, sender = sock.recvfrom(65536)
            except TimeoutError:
                self._watch()
                continue
            except OSError:
                if self.stopped.is_set() or sock.fileno() < 0:
                    return
                continue
            try:
                self.handle(data, sender)
            except OSError:  # the socket closed under a reply (close() from another thread), or unreachable
                if self.stopped.is_set():
                    return
            self._watch()

    def close(self) -> None:
        self.stopped.set()
        self.endpoint.close()
