"""Error types of hsi-cosim: bad input (exit 2) and failed simulations (exit 1)."""
from __future__ import annotations

MAX_MESSAGE = 140  # characters of what is wrong, after the file and the path: one readable line


def one_line(text: str, limit: int = MAX_MESSAGE) -> str:
    """``text`` on one line of at most ``limit`` characters (a long middle, e.g. a quoted value, elided)."""
    text = " ".join(str(text).split())
    if len(text) <= limit:
        return text
    keep = limit - 5
    return f"{text[:keep * 2 // 3]} ... {text[-(keep - keep * 2 // 3):]}"


class InputError(Exception):
    """Bad input: a malformed scenario, an unknown variable, a non-physical value.

    The message is one line naming the file, the path inside it and what was expected (at most MAX_MESSAGE
    characters of it).
    """

    def __init__(self, source: str, path: str, message: str) -> None:
        where = f"{source}: {path}" if path else source
        message = one_line(message)
        super().__init__(f"{where}: {message}")
        self.source, self.path, self.message = source, path, message


class SimulationError(Exception):
    """A run failed: names the FMU instance, the simulation time and the cause."""

    def __init__(self, instance: str, time: float, cause: str) -> None:
        super().__init__(f"instance {instance!r} failed at t = {time:.6g} s: {cause}")
        self.instance, self.time, self.cause = instance, time, cause
