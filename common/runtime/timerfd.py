"""A kernel periodic timer (Linux timerfd) whose expirations the event loop reads.

Measured on this project's 2-core machine at 1600 Hz: a loop on asyncio.sleep under
uvloop fires in bursts (libuv timers have millisecond resolution: median period
1.1 ms), while a timerfd read by the event loop through ``add_reader`` held a
625 us median period.  Python 3.11 has no ``os.timerfd_create`` (3.13 adds it), so
this binds the three libc calls with ctypes.  ``bench/timer_floor.py`` measures a
bare loop of each kind.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import os
import time

CLOCK_MONOTONIC = 1
TFD_NONBLOCK = 0o4000
TFD_CLOEXEC = 0o2000000
TFD_TIMER_ABSTIME = 1


class _Timespec(ctypes.Structure):
    _fields_ = [("tv_sec", ctypes.c_long), ("tv_nsec", ctypes.c_long)]


class _Itimerspec(ctypes.Structure):
    _fields_ = [("it_interval", _Timespec), ("it_value", _Timespec)]


_libc = None


def _lib():
    global _libc
    if _libc is None:
        try:
            lib = ctypes.CDLL(ctypes.util.find_library("c") or "libc.so.6", use_errno=True)
            lib.timerfd_create.argtypes = [ctypes.c_int, ctypes.c_int]
            lib.timerfd_create.restype = ctypes.c_int
            lib.timerfd_settime.argtypes = [ctypes.c_int, ctypes.c_int, ctypes.POINTER(_Itimerspec),
                                            ctypes.POINTER(_Itimerspec)]
            lib.timerfd_settime.restype = ctypes.c_int
        except (OSError, AttributeError) as exc:
            raise OSError(f"timerfd is not available on this system: {exc}") from None
        _libc = lib
    return _libc


class PeriodicTimer:
    """A non-blocking timerfd firing every ``period_s``; ``read()`` returns expirations since the last read.

    The expirations fall on a fixed grid of CLOCK_MONOTONIC: at k * period + phase * period
    (``phase`` in [0, 1)).  Two loops on one host with the same period and different phases
    never fire together, whenever each was started (common.runtime.daemon uses it to put the
    slave's ticks half a period after the master's).
    """

    def __init__(self, period_s: float, phase: float = 0.0) -> None:
        if not period_s > 0:
            raise ValueError("period must be positive")
        if not 0.0 <= phase < 1.0:
            raise ValueError("phase must be within [0, 1)")
        lib = _lib()
        fd = lib.timerfd_create(CLOCK_MONOTONIC, TFD_NONBLOCK | TFD_CLOEXEC)
        if fd < 0:
            err = ctypes.get_errno()
            raise OSError(err, f"timerfd_create: {os.strerror(err)}")
        self.fd = fd
        ns = int(round(period_s * 1e9))
        offset = int(round(phase * ns))
        # the first expiry on the grid at least one period ahead (the grid is absolute)
        first = ((time.clock_gettime_ns(time.CLOCK_MONOTONIC) - offset) // ns + 2) * ns + offset
        self.period_ns = ns
        self.first_ns = first
        spec = _Itimerspec(_Timespec(ns // 1_000_000_000, ns % 1_000_000_000),
                           _Timespec(first // 1_000_000_000, first % 1_000_000_000))
        if lib.timerfd_settime(fd, TFD_TIMER_ABSTIME, ctypes.byref(spec), None) != 0:
            err = ctypes.get_errno()
            os.close(fd)
            raise OSError(err, f"timerfd_settime: {os.strerror(err)}")

    def read(self) -> int:
        try:
            return int.from_bytes(os.read(self.fd, 8), "little")
        except BlockingIOError:
            return 0

    def close(self) -> None:
        if self.fd >= 0:
            os.close(self.fd)
            self.fd = -1
