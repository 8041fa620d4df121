"""Input and output derivatives of an hsi-cosim FMU: the :class:`Derivatives` mixin of HsiModel (FMI 2.0).

Input derivatives (canInterpolateInputs): a model with INTERPOLATES_INPUTS = True takes the time derivatives
of its Real vector inputs at the start of a step (fmi2SetRealInputDerivatives, served by the FMU's binary),
valid for that step: ``input_rates(name)`` gives them (``input_rate_views(name)``: zeros where none were
given), so that a model can integrate with the input's polynomial u + du tau + d2u tau^2/2 as it moves over
the step instead of held (docs/master.md, "Coupling"). The binary writes them into ``_rates`` (zeroed before
a step's first, refused for a list with an element that is not an input) and sets the flag interpolating,
which doStep clears.

Output derivatives (maxOutputDerivativeOrder): a model with OUTPUT_DERIVATIVE_ORDER = 1 fills
``output_rate(name)`` in ``compute_output_rates()`` (fmi2GetRealOutputDerivatives, served by the binary
too); HsiModel computes them with the outputs where input derivatives were given (a master that
extrapolates asks for them next), and the flag rates fresh lets the binary copy them without Python.
"""
from __future__ import annotations

from typing import Any

import numpy as np

from components.fmus.declarations import Status


class Derivatives:
    """Mixin of HsiModel: the views of the input and output derivatives over the store's positions, and the
    calls that read and fill them (needs ``_store``, ``_offset``, ``_flags``, ``OUTPUT_DERIVATIVE_ORDER``,
    ``_refresh``, ``_reported`` and ``log`` of HsiModel)."""

    def _make_rates(self, vectors: list[Any]) -> None:
        """The derivatives' arrays (the binary holds them: made once, written in place) and their views."""
        n = self._store.size
        self._rates = np.zeros((2, n))  # the inputs' first and second derivatives, at the store's positions
        self._output_rates = np.zeros((max(1, self.OUTPUT_DERIVATIVE_ORDER), n))  # one row per order given
        spans = {v.name: slice(self._offset[v.name], self._offset[v.name] + v.size) for v in vectors}
        inputs = [v.name for v in vectors if v.causality == "input"]
        self._rate_views = {name: (self._rates[0, spans[name]], self._rates[1, spans[name]]) for name in inputs}
        self._held_views = {name: (np.zeros(du.size), np.zeros(du.size)) for name, (du, _) in self._rate_views.items()}
        self._output_rate_views = {v.name: [row[spans[v.name]] for row in self._output_rates]
                                   for v in vectors if v.causality == "output"}

    def input_rates(self, name: str) -> tuple[np.ndarray, np.ndarray] | None:
        """(du, d2u) of the vector input ``name`` for the step under way (views), None when none were given."""
        return self._rate_views[name] if self._flags[2] else None  # the flag _interpolating, read directly

    def input_rate_views(self, name: str) -> tuple[np.ndarray, np.ndarray]:
        """(du, d2u) of the vector input ``name`` as input_rates, but zeros where none were given (held), for a
        model whose held step is the moving one with zero rates."""
        return (self._rate_views if self._flags[2] else self._held_views)[name]

    def first_rates(self, *names: str) -> tuple[np.ndarray, np.ndarray]:
        """The first derivatives of the vector inputs ``names``, consecutive in the store, as one array made once
        for a model's hot path: (zeros, the given ones), to index by the flag interpolating (``self._flags[2]``)
        as input_rate_views chooses."""
        first, last = self._offset[names[0]], self._offset[names[-1]] + self._rate_views[names[-1]][0].size
        if last - first != sum(self._rate_views[n][0].size for n in names):
            raise ValueError(f"inputs {', '.join(names)} are not consecutive in the store")
        return np.zeros(last - first), self._rates[0, first:last]

    def output_rate(self, name: str, order: int = 1) -> np.ndarray:
        """The time derivative of that order of the vector output ``name`` now (a view compute_output_rates
        fills)."""
        return self._output_rate_views[name][order - 1]

    def compute_output_rates(self) -> None:
        """Hook of a model with OUTPUT_DERIVATIVE_ORDER >= 1: write d(output)/dt at the present time, for the
        present inputs and their derivatives (input_rates; none given: held), into output_rate(name) of every
        output (each derivative order the model gives), with the outputs up to date."""
        raise NotImplementedError

    def output_rates(self, order: int) -> bool:
        """fmi2GetRealOutputDerivatives (served by the FMU's binary): fill the output derivatives up to
        ``order``; False (the cause logged) when the model gives none of that order or computing them fails."""
        if not 1 <= order <= self.OUTPUT_DERIVATIVE_ORDER:
            self.log(f"{self.instance_name}: output derivatives of order {order} asked; this FMU gives orders 1 to "
                     f"{self.OUTPUT_DERIVATIVE_ORDER} (maxOutputDerivativeOrder)", Status.error)
            return False
        return self._reported("output derivatives", self._fill_output_rates)

    def _fill_output_rates(self) -> None:
        self._refresh()
        if not self._rates_fresh:
            self.compute_output_rates()  # writes every output's, so nothing of another instant stays
            self._rates_fresh = True
