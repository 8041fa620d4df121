"""Coupling orders: how an input follows its source between communication points (docs/master.md, "Coupling").

Every input is set once per communication point of its instance, from the source output there. With the
zero-order hold (``hold``, the default) the value is held over the step, which makes the co-simulation first
order in the step. The other orders extrapolate from the last points the source output took at this input's
points, spaced by the instance's step H (Arnold, Clauss and Schierz 2013):

- ``linear``: u(t_k + s) = u_k + du s, du = (u_k - u_(k-1))/H;
- ``quadratic``: + d2u s^2/2, du = (3 u_k - 4 u_(k-1) + u_(k-2))/(2 H), d2u = (u_k - 2 u_(k-1) + u_(k-2))/H^2;
- ``continuous``: Busch's extrapolated interpolation (2016) of degree 1, the line from where the previous
  step's line ended to the linear extrapolation at t_(k+1) = 2 u_k - u_(k-1): continuous at the points, where
  plain extrapolation jumps (the value given at t_k is then that end point, not u_k).

The first points fall back to lower orders (no history: hold). Where the source's FMU gives output
derivatives (maxOutputDerivativeOrder >= 1) du is its dy at t_k, from the first point on, and a quadratic's
d2u the change of dy over the last step: a source whose output jumps at t_k (an operator's new target) is
then extrapolated from its slope after the jump, not across it. An FMU that declares canInterpolateInputs
(FMI 2.0) gets the value at t_k and the derivatives (fmi2SetRealInputDerivatives), and integrates with the
polynomial. Any other FMU can only be given one value per step, and the master does not know what the FMU
does with it: it gets u_k, held (the master builds no CoupledTransfer for it). The polynomial's mean over
the step, which a zero-order-hold integrator would need, shifts a sampling block's samples by H/2 (a delay
line's: on the paper loop it kept the co-simulation first order, docs/master.md).
"""
from __future__ import annotations

from dataclasses import dataclass, field

import numpy as np

from hsi_cosim.engine.fmu import FmuInstance

COUPLINGS = ("hold", "linear", "quadratic", "continuous")


@dataclass
class CoupledTransfer:
    """A batched set of inputs with coupling orders into an FMU that takes input derivatives (see the module):
    like InputTransfer, and the derivatives from the history of the sources at this transfer's points.

    Every order is linear in what the transfer remembers, z = [u_k, u_(k-1), u_(k-2), dy_k, dy_(k-1), the
    continuous lines' last ends] (n each): the values, the first and second derivatives it sends and the
    lines' new ends are one matrix product M z, with one M per history length (one point, two, three or more),
    written straight into the buffers of the FMI calls.
    """

    instance: FmuInstance  # an FMI 2.0 one (fmi2SetRealInputDerivatives)
    sources: np.ndarray
    names: list[str]  # the inputs
    kinds: list[str]  # per input, one of COUPLINGS
    step: float  # the instance's communication step H
    dy: np.ndarray | None = None  # the sources' first derivatives (the master's, where their FMUs give them)
    derived: np.ndarray | None = None  # per input: whether dy has its source's derivative
    seen: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        kinds = np.array(self.kinds)
        given = np.zeros(len(kinds), dtype=bool) if self.derived is None or self.dy is None else self.derived
        self.source_rates = bool(np.any(given & (kinds != "hold")))  # whether any input takes dy
        self.coupled = np.flatnonzero(kinds != "hold")
        self.quadratic = np.flatnonzero(kinds == "quadratic")
        self.continuous = np.flatnonzero(kinds == "continuous")
        self.maps = [_map(kinds, given & (kinds != "hold"), self.step, level) for level in range(3)]
        self.z = np.zeros(6 * len(kinds))
        self.out = np.zeros(self.maps[0].shape[0])
        n, nc, nq, z, out = len(kinds), len(self.coupled), len(self.quadratic), self.z, self.out
        # views made once: the hot path below is a few numpy calls and the FMI calls
        self._older, self._newer, self._now = z[n:3 * n], z[:2 * n], z[:n]
        self._rate_older, self._rate_now = z[4 * n:5 * n], z[3 * n:4 * n]
        self._ends = out[n + nc + nq:]
        self._line_ends = 5 * n + self.continuous
        # the FMI calls' values are out's: the values, every coupled input's first derivative, the quadratic's
        # second
        self.buffers = self.instance.buffers(self.names, out[:n])
        self.first = self.instance.rate_buffers([self.names[i] for i in self.coupled], 1, out[n:n + nc])
        self.second = self.instance.rate_buffers([self.names[i] for i in self.quadratic], 2, out[n + nc:n + nc + nq])

    def apply(self, y: np.ndarray) -> None:
        self._older[:] = self._newer  # the history one point older (numpy buffers the overlapping copy)
        y.take(self.sources, out=self._now, mode="clip")
        if self.source_rates:
            self._rate_older[:] = self._rate_now
            self.dy.take(self.sources, out=self._rate_now, mode="clip")
        self.seen += 1
        np.dot(self.maps[self.seen - 1 if self.seen < 3 else 2], self.z, out=self.out)
        self.instance.send(self.buffers)
        self.instance.send_rates(self.first)
        if self.second.size:
            self.instance.send_rates(self.second)
        if self.continuous.size:
            self.z[self._line_ends] = self._ends


@dataclass
class LinearTransfer:
    """CoupledTransfer's most common case in two array operations instead of its five: every input ``linear``,
    du its source's derivative where ``derived`` (from the first point on), else the backward difference
    (u_k - u_(k-1))/H of its own points (the first point held).

    z = [u (n) | the derived inputs' dy (nd) | u (n)]: u_k goes into the two u blocks in turn, so that
    u_(k-1) is in the other; one gather from ``y_dy`` (the master's y and dy in one array, dy's positions y's
    plus len(y)) fills u_k's block and the dy beside it, du is one product D z (a D per block, and one for
    the first point), and the block's FMI buffer sends u_k.
    """

    instance: FmuInstance  # an FMI 2.0 one (fmi2SetRealInputDerivatives)
    sources: np.ndarray
    names: list[str]  # the inputs
    step: float  # the instance's communication step H
    y_dy: np.ndarray  # the master's outputs y and their derivatives dy, in one array
    derived: np.ndarray | None = None  # per input: whether dy has its source's derivative
    seen: int = field(init=False, default=0)

    def __post_init__(self) -> None:
        n = len(self.names)
        derived = np.flatnonzero(self.derived) if self.derived is not None else np.zeros(0, dtype=np.intp)
        nd, dy_positions = derived.size, self.sources[derived] + self.y_dy.size // 2
        self.z, self.rate = np.zeros(2 * n + nd), np.zeros(n)
        self.first = self.instance.rate_buffers(self.names, 1, self.rate)
        starts, rows = (0, n + nd), np.arange(n)

        def derivative_map(now: int | None) -> np.ndarray:
            """D for u_k in block ``now`` (None: the first point, held)."""
            D = np.zeros((n, 2 * n + nd))
            if now is not None:
                D[rows, starts[now] + rows] = 1.0 / self.step
                D[rows, starts[1 - now] + rows] = -1.0 / self.step
            D[derived] = 0.0
            D[derived, n + np.arange(nd)] = 1.0
            return D

        # per block of u_k: the gather's positions in y_dy and target (the block and the dy beside it), D and the
        # block's FMI buffer
        gathers = (np.concatenate([self.sources, dy_positions]), np.concatenate([dy_positions, self.sources]))
        into = (self.z[:n + nd], self.z[n:])
        values = tuple(self.instance.buffers(self.names, self.z[b:b + n]) for b in starts)
        self._plans = tuple((gathers[b], into[b], derivative_map(b), values[b]) for b in (0, 1))
        self._first_plan = (gathers[1], into[1], derivative_map(None), values[1])  # seen 1: block 1

    def apply(self, y: np.ndarray) -> None:  # y is y_dy's first half
        self.seen += 1
        gather, into, D, values = self._plans[self.seen & 1] if self.seen > 1 else self._first_plan
        self.y_dy.take(gather, out=into, mode="clip")
        np.dot(D, self.z, out=self.rate)
        self.instance.send(values)
        self.instance.send_rates(self.first)


def _map(kinds: np.ndarray, given: np.ndarray, H: float, level: int) -> np.ndarray:
    """M of CoupledTransfer for a history of level + 1 points (1, 2, 3 or more): rows the values (n), the first
    derivatives of the coupled inputs, the second of the quadratic ones and the continuous lines' new ends;
    columns z's (see CoupledTransfer)."""
    n = len(kinds)
    h = [np.arange(n) + j * n for j in range(3)]  # z's columns of u_k, u_(k-1), u_(k-2) per input
    g0, g1, end = np.arange(n) + 3 * n, np.arange(n) + 4 * n, np.arange(n) + 5 * n
    start, rate, second = np.zeros((n, 6 * n)), np.zeros((n, 6 * n)), np.zeros((n, 6 * n))
    for i, kind in enumerate(kinds):
        if given[i]:  # the source's own derivative, from the first point on
            rate[i, g0[i]] = 1.0
            if kind == "quadratic" and level >= 1:
                second[i, g0[i]], second[i, g1[i]] = 1.0 / H, -1.0 / H
        elif kind == "quadratic" and level >= 2:  # the parabola through three points
            rate[i, [h[0][i], h[1][i], h[2][i]]] = np.array([3.0, -4.0, 1.0]) / (2.0 * H)
            second[i, [h[0][i], h[1][i], h[2][i]]] = np.array([1.0, -2.0, 1.0]) / (H * H)
        elif kind != "hold" and level >= 1:  # the backward difference
            rate[i, h[0][i]], rate[i, h[1][i]] = 1.0 / H, -1.0 / H
        start[i, h[0][i]] = 1.0
    line_end = start + H * rate  # the linear extrapolation at t_(k+1): where a continuous line ends
    c = np.flatnonzero(kinds == "continuous")
    if level >= 1:  # from where the last line ended
        start[c] = 0.0
        start[c, end[c]] = 1.0
    rate[c] = (line_end[c] - start[c]) / H
    return np.vstack([start, rate[kinds != "hold"], second[kinds == "quadratic"], line_end[c]])
