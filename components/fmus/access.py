"""Value access: how a getReal/setReal (getFloat64/setFloat64) valueReference list maps onto an FMU's attributes.

:class:`ValueAccess` is a mixin of :class:`~components.fmus.model_base.HsiModel`: each list's
plan is made once, and a batched get or set of vector elements is one numpy operation on the
contiguous store that every vector attribute is a view of.

Direct access: the FMU's binary (fmu_build/native/direct.c) serves getReal/setReal of vector elements,
doStep and the input and output derivatives itself, without pythonfmu's per-call conversions. While it
instantiates a slave it leaves an empty list in ``sys._hsi_cosim_direct`` under the thread's ident; the slave
puts :meth:`ValueAccess._direct_access` there (``offer_direct_access``), which the loader calls for the
:class:`DirectAccess` once the slave is built. The loader then copies values between the host's arrays and
the store, sets the stale flag from the list's ``Plan.stale_if`` as ``_touch`` does, and calls back into
Python only to recompute stale outputs, to step, to compute output derivatives, and once per new
valueReference list (``_direct_list``). Whatever it cannot serve (scalars, parameters, other types) goes
through pythonfmu as before (docs/fmus.md, "Direct access").
"""
from __future__ import annotations

import sys
import threading
from collections.abc import Callable
from dataclasses import dataclass
from typing import Any, NamedTuple

import numpy as np

from components.fmus.declarations import Status


@dataclass(frozen=True)
class Plan:
    """How a getReal/setReal valueReference list maps onto the FMU's attributes.

    runs: (attribute, indices, count) per run of one variable; indices are a slice for
    consecutive elements of a vector, an index array otherwise, None for a scalar.
    flat: the list's vector elements as positions in the vector store (slice or index array;
    None if there are none); scalars: (position in the list, attribute) of its scalar variables.
    parameters: whether writing the list changes a parameter. stale_if[phase]: whether writing it makes
    the outputs stale in that phase (0 running, 1 in Initialization Mode, the value of the ``initializing``
    flag), i.e. whether some output depends on it directly there. The staleness rule is this table, made
    here only: _touch and the loader's setReal (fmu_build/native/direct.c) both just look it up.
    """

    kind: str
    runs: list[tuple[str, Any, int]]
    flat: slice | np.ndarray | None
    scalars: list[tuple[int, str]]
    parameters: bool
    stale_if: bytes


class ValueAccess:
    """Mixin: plans and batched access (needs ``_refs``, ``_offset``, ``_store``, ``_parameters``, the
    feedthrough sets and ``_rate_views`` made by HsiModel.__init__)."""

    def _plan(self, vrs: list[int], kind: str) -> Plan:
        """The plan of a valueReference list (see :class:`Plan`), made once per list."""
        key = (kind, *vrs)
        plan = self._plans.get(key)
        if plan is None:
            plan = self._plans[key] = self._make_plan(vrs, kind)
        return plan

    def _make_plan(self, vrs: list[int], kind: str) -> Plan:
        refs = self._refs[kind]
        runs: list[tuple[str, list[int] | None]] = []
        for vr in vrs:
            if not 0 <= vr < len(refs):
                raise KeyError(f"{self.instance_name}: no {kind} variable with valueReference {vr}")
            name, k = refs[vr]
            if runs and runs[-1][0] == name and k >= 0:
                runs[-1][1].append(k)
            else:
                runs.append((name, [k] if k >= 0 else None))
        names = {name for name, _ in runs}
        flat, scalars = None, []
        if kind == "Real":
            flat = _indices([self._offset[name] + k for name, ks in runs if ks is not None for k in ks] or None)
            scalars = [(pos, refs[vr][0]) for pos, vr in enumerate(vrs) if refs[vr][1] < 0]
        return Plan(kind, [(name, _indices(ks), 1 if ks is None else len(ks)) for name, ks in runs], flat, scalars,
                     bool(names & self._parameters),
                     bytes((bool(names & self._feedthrough), bool(names & self._feedthrough_init))))

    def _get_reals(self, plan: Plan) -> list[float]:
        """The Real values of a plan's list (outputs recomputed first if stale)."""
        if self._stale and self._has_outputs:
            self._refresh()
        out: list[float] = [] if plan.flat is None else self._store[plan.flat].tolist()
        for pos, name in plan.scalars:
            out.insert(pos, float(getattr(self, name)))
        return out

    def _set_reals(self, plan: Plan, values: list[float]) -> None:
        if not plan.scalars:
            if plan.flat is not None:
                self._store[plan.flat] = values
        else:
            pos = 0
            for name, ks, count in plan.runs:
                if ks is None:
                    setattr(self, name, float(values[pos]))
                else:
                    getattr(self, name)[ks] = values[pos:pos + count]
                pos += count
        self._touch(plan)

    def _get_others(self, plan: Plan) -> list[Any]:
        """Integer or String values of a plan's list."""
        cast = str if plan.kind == "String" else int
        return [cast(getattr(self, name)) for name, _, _ in plan.runs]

    def _set_others(self, plan: Plan, values: list[Any]) -> None:
        if plan.kind == "Integer":
            names = ", ".join(name for name, _, _ in plan.runs)
            raise KeyError(f"{self.instance_name}: {names}: structural constants, fixed when the FMU is built")
        for (name, _, _), value in zip(plan.runs, values):
            setattr(self, name, str(value))
        self._touch(plan)

    # ---- direct access (see the module docstring) ---------------------------------------------
    def _direct_access(self) -> DirectAccess:
        """What the loader calls and shares (see DirectAccess); it asks for it once pythonfmu has built the
        slave."""
        return DirectAccess(DIRECT_PROTOCOL, self._store, self._flags, self._direct_refresh, self.do_step,
                            self._direct_list, self.log_queue, self._rates, self.output_rates, self._output_rates)

    def _direct_list(self, vrs: list[int], setting: bool) -> tuple[bytes, bytes] | None:
        """How the loader serves a Real valueReference list: the store positions of its elements (int64) and
        three bytes: for a set, the plan's stale_if and whether every element is an input (the only ones
        whose derivatives it takes); zeros for a get. None where it needs Python (a scalar variable, a
        parameter set, an invalid list)."""
        try:
            plan = self._real_plan(vrs, setting)
        except Exception:  # pythonfmu's path reports it
            return None
        if plan.scalars or (plan.flat is None and vrs) or (setting and plan.parameters):
            return None
        positions = np.arange(self._store.size, dtype=np.int64)[plan.flat if plan.flat is not None else slice(0)]
        if not setting:
            return positions.tobytes(), bytes(3)
        inputs = all(name in self._rate_views for name, _, _ in plan.runs)
        return positions.tobytes(), plan.stale_if + bytes((inputs,))

    def _real_plan(self, vrs: list[int], setting: bool) -> Plan:
        """The plan of a Real valueReference list of the FMI version (raises for an invalid list)."""
        raise NotImplementedError

    def _direct_refresh(self) -> bool:
        """The loader's getReal of stale outputs: recompute them; False (the cause logged) if that fails."""
        return self._reported("outputs", self._refresh) if self._has_outputs else True

    def _reported(self, what: str, compute: Callable[[], None]) -> bool:
        """compute(), for the loader: False with the cause logged if it raises (the host sees an error status
        and this line)."""
        try:
            compute()
            return True
        except Exception as exc:
            self.log(f"{self.instance_name}: {what} at t={self.time:.9g}: {type(exc).__name__}: {exc}",
                     Status.error)
            return False

    def _touch(self, plan: Plan) -> None:
        self._rates_fresh = False  # whatever the list: an output's derivative may depend on any input
        if plan.parameters:
            self._configured = False
            self._stale = True
        elif plan.stale_if[self._initializing]:
            self._stale = True


DIRECT_PROTOCOL = 6  # what direct.c expects of _direct_access; a loader of another protocol ignores the offer


class DirectAccess(NamedTuple):
    """What a slave shares with its loader (fmu_build/native/direct.c, take_offer, reads the fields by position:
    the order is the protocol's)."""

    protocol: int
    store: np.ndarray  # every Real vector, float64, contiguous
    flags: bytearray  # [stale, initializing, interpolating, rates fresh]
    refresh: Callable[[], bool]  # recompute stale outputs
    do_step: Callable[[float, float], bool]
    plan: Callable[[list[int], bool], tuple[bytes, bytes] | None]  # _direct_list
    log_queue: list  # pythonfmu's, flushed by an empty setReal
    rates: np.ndarray  # 2 x the store's size: fmi2SetRealInputDerivatives writes the input derivatives here
    output_rates: Callable[[int], bool]  # fill output_rate_values up to that order
    output_rate_values: np.ndarray  # the store's size per order: fmi2GetRealOutputDerivatives copies them out


def offer_direct_access(slave: Any) -> None:
    """Offer the slave's direct access to the loader instantiating it on this thread, if one waits for it: its
    _direct_access, which the loader calls once pythonfmu has built the slave (whatever the subclasses' and
    pythonfmu's constructors set after this one)."""
    waiting = getattr(sys, "_hsi_cosim_direct", None)
    box = waiting.get(threading.get_ident()) if isinstance(waiting, dict) else None
    if isinstance(box, list):
        box.append(slave._direct_access)


def _indices(ks: list[int] | None) -> slice | np.ndarray | None:
    """A slice for consecutive element indices (a view), else an index array; None for a scalar."""
    if ks is None:
        return None
    if ks == list(range(ks[0], ks[0] + len(ks))):
        return slice(ks[0], ks[0] + len(ks))
    return np.array(ks)
