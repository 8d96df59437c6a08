"""A deadline on a node's teardown that ends the process with the node's own exit code.

Fast DDS 3.2's teardown can deadlock while other processes leave at the same moment
(eProsima/Fast-DDS#6513, #6193). It deadlocks inside rclpy's destroy and shutdown calls, which
hold the GIL: no Python thread or signal handler runs again, so the deadline has to fire in a
thread that needs no GIL. On Linux that is a POSIX timer whose notification (``SIGEV_THREAD``)
calls libc's ``_exit(code)`` itself, with the code as its argument: the exit code still says how
the run went (docs/ros.md, "Exit codes and Ctrl-C"), not that the middleware hung after it.
Elsewhere :func:`faulthandler.dump_traceback_later` does it, with exit code 1.
"""

from __future__ import annotations

import ctypes
import faulthandler
import os
import sys
from collections.abc import Callable

_CLOCK_MONOTONIC = 1
_SIGEV_THREAD = 2


class _SigEvent(ctypes.Structure):
    """``struct sigevent`` (Linux) up to its thread notification, padded past its full size."""
    _fields_ = [("value", ctypes.c_void_p),          # union sigval: the int given to _exit
                ("signo", ctypes.c_int), ("notify", ctypes.c_int),
                ("function", ctypes.c_void_p), ("attribute", ctypes.c_void_p),
                ("_pad", ctypes.c_int * 16)]


class _TimeSpec(ctypes.Structure):
    _fields_ = [("sec", ctypes.c_long), ("nsec", ctypes.c_long)]


class _ITimerSpec(ctypes.Structure):
    _fields_ = [("interval", _TimeSpec), ("value", _TimeSpec)]


def _posix_timer(seconds: float, code: int) -> Callable[[], None] | None:
    """The Linux deadline, or None where libc has no ``timer_create`` to arm it with."""
    if not sys.platform.startswith("linux"):
        return None
    try:
        libc = ctypes.CDLL(None, use_errno=True)
        create, settime, delete = libc.timer_create, libc.timer_settime, libc.timer_delete
        exit_now = ctypes.cast(libc._exit, ctypes.c_void_p).value
    except (OSError, AttributeError):
        return None
    event = _SigEvent(value=code, notify=_SIGEV_THREAD, function=exit_now)
    timer = ctypes.c_void_p()
    if create(_CLOCK_MONOTONIC, ctypes.byref(event), ctypes.byref(timer)) != 0:
        return None
    whole = int(seconds)
    spec = _ITimerSpec(value=_TimeSpec(whole, int((seconds - whole) * 1e9)))
    if settime(timer, 0, ctypes.byref(spec), None) != 0:
        delete(timer)
        return None
    return lambda: delete(timer)


def exit_unless_done_by(seconds: float, code: int) -> Callable[[], None]:
    """End the process with ``code`` (``os._exit``, nothing more runs) after ``seconds`` unless
    the returned function, which cancels that, is called first."""
    cancel = _posix_timer(seconds, code)
    if cancel is not None:
        return cancel
    quiet = open(os.devnull, "w")
    faulthandler.dump_traceback_later(seconds, exit=True, file=quiet)

    def cancel_fallback() -> None:
        faulthandler.cancel_dump_traceback_later()
        quiet.close()
    return cancel_fallback
