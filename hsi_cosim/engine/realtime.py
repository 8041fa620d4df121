"""Real-time scheduling for a paced loop: one CPU of its own and SCHED_FIFO, where the system allows them.

``request()`` pins the calling process to the last CPU it may run on (when it may run on more than one) and
asks for SCHED_FIFO at PRIORITY, with SCHED_RESET_ON_FORK so that a process it starts (the live view) runs
normally; ``Granted.restore()`` puts both back. Nothing here fails a run: what the system refuses is said.
The kernel's real-time throttling (by default 5 % of each second left to other tasks) keeps a loop that
cannot keep up from locking its CPU.
"""
from __future__ import annotations

import os
from dataclasses import dataclass, field

PRIORITY = 10  # of 1..99: above ordinary tasks, below the kernel's own real-time threads


@dataclass
class Granted:
    """What the process got, and what it had before."""

    cpu: int | None = None
    policy: str = "normal"
    refused: list[str] = field(default_factory=list)
    given_back: str | None = None
    _affinity: set[int] | None = None
    _policy: tuple[int, int] | None = None

    @property
    def realtime(self) -> bool:
        return self._policy is not None

    def describe(self) -> str:
        got = f"{self.policy} scheduling" + (f" on CPU {self.cpu}" if self.cpu is not None else "")
        notes = self.refused + ([f"real-time scheduling given back: {self.given_back}"] if self.given_back else [])
        return got + (f" ({'; '.join(notes)})" if notes else "")

    def as_dict(self) -> dict[str, object]:
        return {"cpu": self.cpu, "policy": self.policy, "refused": list(self.refused), "given_back": self.given_back}

    def give_back(self, why: str) -> None:
        """Back to the scheduling the process had (the CPU kept)."""
        self._restore_policy()
        self.policy, self.given_back = "normal", why

    def _restore_policy(self) -> None:
        if self._policy is not None:
            try:
                os.sched_setscheduler(0, self._policy[0], os.sched_param(self._policy[1]))
            except OSError:
                pass
            self._policy = None

    def restore(self) -> None:
        self._restore_policy()
        if self._affinity is not None:
            try:
                os.sched_setaffinity(0, self._affinity)
            except OSError:
                pass


def request() -> Granted:
    """One CPU and SCHED_FIFO for this process, as far as the system allows (see the module docstring)."""
    granted = Granted()
    if not hasattr(os, "sched_setaffinity"):
        granted.refused.append("no CPU affinity on this system")
        return granted
    cpus = os.sched_getaffinity(0)
    if len(cpus) > 1:
        try:
            os.sched_setaffinity(0, {max(cpus)})
            granted.cpu, granted._affinity = max(cpus), cpus
        except OSError as exc:
            granted.refused.append(f"CPU affinity: {exc.strerror or exc}")
    else:
        granted.cpu = next(iter(cpus))
    try:
        before = (os.sched_getscheduler(0), os.sched_getparam(0).sched_priority)
        os.sched_setscheduler(0, os.SCHED_FIFO | os.SCHED_RESET_ON_FORK, os.sched_param(PRIORITY))
        granted.policy, granted._policy = f"SCHED_FIFO priority {PRIORITY}", before
    except (OSError, AttributeError) as exc:
        granted.refused.append(f"real-time scheduling: {getattr(exc, 'strerror', None) or exc}")
    return granted
