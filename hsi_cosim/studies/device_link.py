"""The health of a run's links to hardware (DeviceBridge, RosDevice and RosSwarm instances): summary.json
"device", "ros_device" and "ros", the console, a stop.

Each bridge counts what it accepted and refused (components/fmus/hsi_device_bridge.py);
this observer reads those counts at every point, says on the console when a link is
lost and when it is back (and every few seconds of wall time while datagrams are being
refused or steps come late), and, asked to, ends the run when a link is lost: the
results up to that point are kept, as for any failed run. More than FLOOD_RATE
datagrams refused in a second of wall time is a flood: an attack on the link (or a
sender misconfigured), said once per flood with the counts by reason, kept in the
summary, and named by the live pacer when the run falls behind (``attack``).
"""
from __future__ import annotations

import time
from dataclasses import dataclass
from typing import TextIO

import numpy as np

from components.fmus.hsi_ros_device import COUNTS as ROS_DEVICE_COUNTS
from components.fmus.hsi_ros_swarm import COUNTS as ROS_COUNTS
from hsi_cosim.engine.master import RunView
from hsi_cosim.engine.signals import Signal
from hsi_cosim.errors import SimulationError


@dataclass(frozen=True)
class LinkKind:
    """What the observer reads of one FMU type's link and how it names it."""
    fmu_type: str
    key: str  # its entry in summary.json
    what: str  # "device link"
    safe: str  # what the FMU sends when the link is lost
    messages: str  # what it refuses: "datagrams"
    counters: tuple[str, ...]
    refused: tuple[str, ...]  # the counters of messages refused, by reason


DEVICE = LinkKind("DeviceBridge", "device", "device link", "zero torque", "datagrams",
                  ("received", "late", "out_of_order", "future", "invalid", "bad", "forged", "foreign", "other_session",
                   "saturated", "outages", "outage_time"),
                  ("out_of_order", "future", "invalid", "bad", "forged", "foreign", "other_session"))
ROS = LinkKind("RosSwarm", "ros", "ROS 2 link", "zero commands", "samples", tuple(ROS_COUNTS),
               ("stale", "invalid", "malformed"))
ROS_DEVICE = LinkKind("RosDevice", "ros_device", "ROS 2 device link", "zero force", "samples", tuple(ROS_DEVICE_COUNTS),
                      ("stale", "invalid", "malformed"))
KINDS = (DEVICE, ROS_DEVICE, ROS)
HEALTH_EVERY_S = 5.0
FLOOD_RATE = 100.0  # datagrams refused per second of wall time that make a flood (a clean link refuses none)
FLOOD_WINDOW_S = 0.2  # wall time over which that rate is measured


class DeviceLink:
    """Observer of the instances ``bridges`` of one kind of link; ``stop_if_lost`` ends the run at a lost link."""

    def __init__(self, bridges: list[str], stop_if_lost: bool = False, status: TextIO | None = None,
                 kind: LinkKind = DEVICE) -> None:
        self.bridges, self.stop_if_lost, self.status, self.kind = list(bridges), stop_if_lost, status, kind
        self.signals = [Signal(b, v) for b in self.bridges for v in (*kind.counters, "link_lost")]
        self._last = np.zeros(len(self.signals))
        self.lost_at: dict[str, float] = {}
        self.stopped_at: tuple[str, float] | None = None

    def on_start(self, view: RunView) -> None:
        self._view = view
        self._idx = view.indices(self.signals)
        self._width = len(self.kind.counters) + 1
        self._lost = np.zeros(len(self.bridges), dtype=bool)
        self._next_health = time.monotonic() + HEALTH_EVERY_S
        self._shown = np.zeros(len(self.signals))
        self._refused_idx = [k * self._width + self.kind.counters.index(c) for k in range(len(self.bridges))
                             for c in self.kind.refused]
        self._flood_mark = (time.monotonic(), 0.0)
        self.attack: str | None = None  # what the flood under way is (also in the view's conditions)
        self.floods: list[dict] = []

    def _say(self, text: str) -> None:
        if self.status is not None:
            print(f"hsi-cosim: {text}", file=self.status, flush=True)

    def on_step(self, t: float, y: np.ndarray) -> None:
        y.take(self._idx, out=self._last)
        lost = self._last[self._width - 1::self._width] > 0.5
        for k in np.flatnonzero(lost != self._lost):
            name = self.bridges[k]
            if lost[k]:
                self.lost_at.setdefault(name, t)
                self._say(f"{self.kind.what} of {name} lost at t = {t:.6g} s ({self.kind.safe} sent)")
            else:
                self._say(f"{self.kind.what} of {name} back at t = {t:.6g} s")
        self._lost = lost
        if self.stop_if_lost and lost.any():
            name = self.bridges[int(np.argmax(lost))]
            self.stopped_at = (name, t)
            self._view.stop(name, t, f"the {self.kind.what} was lost (no valid state for link_timeout); "
                                     "--stop-if-link-lost ends the run")
            return
        now = time.monotonic()
        if now - self._flood_mark[0] >= FLOOD_WINDOW_S:
            self._flood(t, now)
        if self.status is not None and now >= self._next_health:
            self._next_health = now + HEALTH_EVERY_S
            if np.any(self._last != self._shown):
                self._shown = self._last.copy()
                for name, c in self.summary().items():
                    refused = sum(c["refused"].values())
                    late = c.get("late", 0.0)  # a free-running bridge that waits for nothing has no late steps
                    if refused or late:
                        self._say(f"{self.kind.what} of {name} at t = {t:.6g} s: {c['received']:.0f} states, "
                                  f"{late:.0f} late steps, {refused:.0f} {self.kind.messages} refused")

    def _flood(self, t: float, now: float) -> None:
        """Whether messages are refused at a flood's rate: said once at its start, kept in ``floods``."""
        refused = float(self._last[self._refused_idx].sum())
        since, before = self._flood_mark
        rate = (refused - before) / (now - since)
        self._flood_mark = (now, refused)
        if rate < FLOOD_RATE:
            self.attack = None
            self._view.conditions.pop(self.kind.what, None)
            return
        if self.attack is None:
            counts = {n: c["refused"] for n, c in self.summary().items() if any(c["refused"].values())}
            reasons = "; ".join(f"{n}: " + ", ".join(f"{v:.0f} {r}" for r, v in c.items() if v)
                                for n, c in counts.items())
            self.attack = (f"the {self.kind.what} is flooded ({rate:.0f} {self.kind.messages} refused a second; "
                           f"{reasons}): an "
                           "attack on the link or a misconfigured sender, not this machine")
            self.floods.append({"t": t, "rate_per_s": rate, "refused": counts})
            self._view.conditions[self.kind.what] = self.attack
            self._say(f"warning: at t = {t:.6g} s {self.attack}")
        else:
            self.floods[-1]["rate_per_s"] = max(self.floods[-1]["rate_per_s"], rate)

    def on_finish(self, view: RunView, error: SimulationError | None) -> None:
        pass

    def summary(self) -> dict[str, dict]:
        """Every counter of every bridge at the last point reached, the refusals by reason, and the outages."""
        out = {}
        for k, name in enumerate(self.bridges):
            counters, refused = self.kind.counters, self.kind.refused
            row = dict(zip(counters, self._last[k * self._width:(k + 1) * self._width].tolist()))
            out[name] = {**{c: row[c] for c in counters if c not in refused},
                         "refused": {c: row[c] for c in refused},
                         "link_lost_at_end": bool(self._last[(k + 1) * self._width - 1] > 0.5),
                         "first_outage_at_s": self.lost_at.get(name)}
            if self.stopped_at and self.stopped_at[0] == name:
                out[name]["run_stopped_at_s"] = self.stopped_at[1]
        return out
