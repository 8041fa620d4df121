"""The pythonfmu reference-count guard.

pythonfmu 0.7.0 and pythonfmu3 0.3.4 release their references to the slave class, the
instance and the log queue once when a Python call raises (PySlaveInstance::handle_py_exception)
and again when the instance is freed, without clearing them: the second release corrupts
memory. One extra reference taken before an exception leaves the FMU balances it
(``HsiModel.DOUBLE_RELEASE_ON_ERROR``, set by the FMI version's slave class). Every FMI call
of an FMU that may raise goes through :func:`fmi_call`.
"""
from __future__ import annotations

import ctypes
import functools
from typing import Any


def fmi_call(method):  # decorator
    """Let an exception leave an FMI call safely (see HsiModel.DOUBLE_RELEASE_ON_ERROR); its text reaches the host."""

    @functools.wraps(method)
    def wrapper(self, *args):
        try:
            return method(self, *args)
        except BaseException:  # an interrupt (KeyboardInterrupt, SystemExit) leaves through pythonfmu all the same
            _balance_release(self)
            raise

    return wrapper


def _balance_release(slave: Any) -> None:
    """Before an exception leaves an FMI call: the extra references of HsiModel.DOUBLE_RELEASE_ON_ERROR."""
    if slave.DOUBLE_RELEASE_ON_ERROR:
        for obj in (type(slave), slave, slave.log_queue):
            ctypes.pythonapi.Py_IncRef(ctypes.py_object(obj))
