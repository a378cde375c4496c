"""A process exit that needs no Python: `_exit(status)` run by a POSIX timer on a thread of the C
library's own (`timer_create` with SIGEV_THREAD), so it happens on time even while the main
thread is blocked inside a C extension that holds the GIL, where no Python thread, signal
handler or `threading.Timer` can run any more. Linux (glibc or musl) only; elsewhere
`ExitTimer.start` returns None and the caller goes without.
"""

from __future__ import annotations

import ctypes
import sys

_CLOCK_MONOTONIC = 1
_SIGEV_THREAD = 2


class _SigEvent(ctypes.Structure):
    # struct sigevent on Linux (64 bytes): the value, signo, notify, then the union, whose
    # SIGEV_THREAD member is (function, attributes)
    _fields_ = [("sigev_value", ctypes.c_void_p), ("sigev_signo", ctypes.c_int),
                ("sigev_notify", ctypes.c_int), ("sigev_notify_function", ctypes.c_void_p),
                ("sigev_notify_attributes", ctypes.c_void_p), ("_pad", ctypes.c_int * 8)]


class _TimeSpec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class _ITimerSpec(ctypes.Structure):
    _fields_ = [("it_interval", _TimeSpec), ("it_value", _TimeSpec)]


class ExitTimer:
    """`ExitTimer.start(seconds, status)` -> a timer that ends the process with `status` after
    `seconds` unless `cancel()`ed first; None where POSIX timers are not available."""

    def __init__(self, libc, timer_id):
        self._libc, self._timer_id = libc, timer_id

    @classmethod
    def start(cls, seconds: float, status: int) -> ExitTimer | None:
        if not sys.platform.startswith("linux") or ctypes.sizeof(_SigEvent) != 64:
            return None
        try:
            libc = ctypes.CDLL(None, use_errno=True)
            exit_now = ctypes.cast(libc._exit, ctypes.c_void_p).value
            timer_create, timer_settime = libc.timer_create, libc.timer_settime
        except (OSError, AttributeError):
            return None
        # _exit takes an int; the timer passes its union sigval (an int or a pointer) the same
        # way, in the first argument register
        event = _SigEvent(sigev_value=status, sigev_notify=_SIGEV_THREAD,
                          sigev_notify_function=exit_now)
        timer_id = ctypes.c_void_p()
        if timer_create(_CLOCK_MONOTONIC, ctypes.byref(event), ctypes.byref(timer_id)) != 0:
            return None
        seconds = max(0.0, seconds)
        whole = int(seconds)
        when = _ITimerSpec(it_value=_TimeSpec(whole, max(1, int((seconds - whole) * 1e9))))
        if timer_settime(timer_id, 0, ctypes.byref(when), None) != 0:
            libc.timer_delete(timer_id)
            return None
        return cls(libc, timer_id)

    def cancel(self) -> None:
        if self._timer_id is not None:
            self._libc.timer_delete(self._timer_id)
            self._timer_id = None
