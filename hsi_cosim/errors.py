"""Error types of hsi-cosim: bad input (exit 2) and failed simulations (exit 1)."""
from __future__ import annotations


class InputError(Exception):
    """Bad input: a malformed scenario, an unknown variable, a non-physical value.

    The message is one line naming the file, the path inside it and what was expected.
    """

    def __init__(self, source: str, path: str, message: str) -> None:
        where = f"{source}: {path}" if path else source
        super().__init__(f"{where}: {message}")
        self.source, self.path, self.message = source, path, message


class SimulationError(Exception):
    """A run failed: names the FMU instance, the simulation time and the cause."""

    def __init__(self, instance: str, time: float, cause: str) -> None:
        super().__init__(f"instance {instance!r} failed at t = {time:.6g} s: {cause}")
        self.instance, self.time, self.cause = instance, time, cause
