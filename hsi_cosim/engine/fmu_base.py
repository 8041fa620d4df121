"""What the FMI 2.0 and FMI 3.0 instances share: opening, calls with one status check, failures, closing.

:class:`FmuBase` is the base of :class:`~hsi_cosim.engine.fmu2.Fmu2Instance` and
:class:`~hsi_cosim.engine.fmu3.Fmu3Instance`, which drive fmpy.fmi2.FMU2Slave and
fmpy.fmi3.FMU3Slave. Log messages of the FMU are collected per instance so that a
failure can be reported with the FMU's own words.
"""
from __future__ import annotations

import ctypes
from typing import Any

import numpy as np
from fmpy.fmi1 import FMICallException

from hsi_cosim.engine.interface import interface
from hsi_cosim.errors import SimulationError

STATUS = {0: "ok", 1: "warning", 2: "discard", 3: "error", 4: "fatal", 5: "pending"}
_RAW = ctypes.CFUNCTYPE(ctypes.c_int)


def raw_function(dll: ctypes.CDLL, name: str) -> Any:
    """An FMI function of the library without argument types, for the per-step calls: given ready ctypes
    arguments (c_void_p, c_size_t, arrays) it converts nothing, 0.4 us a call less than FMPy's prototypes."""
    return _RAW(ctypes.cast(getattr(dll, name), ctypes.c_void_p).value)


class FmuBase:
    """An FMU instance with batched, preallocated Real access (the subclasses give the FMI calls).

    Subclasses set ``slave`` (FMPy's slave object) and implement instantiate, set_start_values,
    enter_initialization, exit_initialization, buffers, send, get_outputs, do_step and _free.
    """

    def __init__(self, name: str, path: str) -> None:
        self.interface = interface(path)
        if self.interface.model_description.coSimulation is None:
            raise ValueError(f"{path} is not a co-simulation FMU")
        self.name, self.path, self.time = name, path, 0.0
        self.vars = self.interface.variables
        self.messages: list[str] = []
        self.slave: Any = None
        self._instantiated = False
        self.fatal = False  # after a fatal status the standard allows only freeing the instance

    # ---- logging and errors -----------------------------------------------------------
    def _message(self, status: int, message: bytes | str) -> None:
        text = message.decode("utf-8", "replace") if isinstance(message, bytes) else str(message)
        self.messages.append(f"[{STATUS.get(status, status)}] {text}")

    def failure(self, what: str, exc: Exception | None = None) -> SimulationError:
        """A SimulationError for this instance with the FMU's last log messages."""
        cause = what
        if isinstance(exc, FMICallException):
            self.fatal |= exc.status == 4
            cause += f" returned {STATUS.get(exc.status, exc.status)}"
        elif exc is not None:
            cause += f": {exc}"
        ok = f"[{STATUS[0]}] "  # as _message writes it; such lines (which path serves it) are no cause
        said = [m for m in self.messages if not m.startswith(ok)]
        if said:
            cause += " -- " + " | ".join(m.replace("\n", " ") for m in said[-3:])
        return SimulationError(self.name, self.time, cause)

    def call(self, what: str, fn, *args):
        try:
            return fn(*args)
        except Exception as exc:  # FMICallException, or an OSError from the library
            raise self.failure(what, exc) from None

    def check(self, what: str, status: int) -> None:
        """The status of a raw FMI call, as FMPy would judge it: above warning, a failure."""
        if status > 1:
            raise self.failure(what, FMICallException(what, status)) from None

    # ---- lifecycle --------------------------------------------------------------------
    def close(self) -> None:
        """Terminate and free, whatever state the instance is in."""
        if self._instantiated:
            if not self.fatal:
                try:
                    self.slave.terminate()
                except Exception:  # a failed instance may refuse terminate; free it anyway
                    pass
            try:
                # freeInstance without FMPy's dlclose: a pythonfmu library is kept loaded for the life of
                # the process (its code may still be referenced from the shared interpreter), and the next
                # instance of the same extracted FMU reuses it.
                self._free()
            except Exception:  # freed all the same
                pass
            self._instantiated = False

    def _free(self) -> None:
        raise NotImplementedError

    # ---- batched real access ----------------------------------------------------------
    def bind(self, inputs: list[str], outputs: list[str]) -> None:
        """Fix the scalar inputs and outputs that set_inputs/get_outputs exchange."""
        self._in = self.buffers(inputs)
        self._out = self.buffers(outputs)
        self.inputs, self.outputs = list(inputs), list(outputs)

    def buffers(self, names: list[str]) -> Any:
        raise NotImplementedError

    @property
    def interpolates(self) -> bool:
        """Whether the FMU takes input derivatives within a step (FMI 2.0's canInterpolateInputs)."""
        return False

    def rate_buffers(self, names: list[str], order: int, over: Any = None) -> Any:
        raise NotImplementedError(f"{self.name}: the FMU takes no input derivatives")

    @property
    def output_derivative_order(self) -> int:
        """The highest order of output derivatives the FMU gives (FMI 2.0's maxOutputDerivativeOrder)."""
        return 0

    def get_output_rates(self) -> np.ndarray:
        """The first derivatives of the bound outputs now (a view, valid until the next call)."""
        raise NotImplementedError(f"{self.name}: the FMU gives no output derivatives")

    def send_rates(self, buf: Any) -> None:
        raise NotImplementedError(f"{self.name}: the FMU takes no input derivatives")

    def send(self, buf: Any) -> None:
        raise NotImplementedError

    def set_inputs(self, values: np.ndarray, which: Any = None) -> None:
        """One batched set of the bound inputs (or of the subset ``which``)."""
        buf = self._in if which is None else which
        buf.view[:] = values
        self.send(buf)
