"""The fake libHD (tests/fake_hd/fake_hd.c): built once per test session with gcc, and a
ctypes handle on its test controls."""

from __future__ import annotations

import ctypes
import shutil
import subprocess
import tempfile
import time
from pathlib import Path

SRC = Path(__file__).parent / "fake_hd" / "fake_hd.c"
_BUILT: dict[str, str] = {}

HD_WARM_MOTORS = 0x0200
HD_EXCEEDED_MAX_VELOCITY = 0x0203
HD_DEVICE_FAULT = 0x0300
HD_COMM_ERROR = 0x0302
HD_CALIBRATION_OK = 0x5000
HD_CALIBRATION_NEEDS_UPDATE = 0x5001
HD_CALIBRATION_NEEDS_MANUAL_INPUT = 0x5002


def build() -> str | None:
    """Path of the compiled fake, or None without a C compiler (the callers skip and say so)."""
    if "path" in _BUILT:
        return _BUILT["path"]
    gcc = shutil.which("gcc") or shutil.which("cc")
    if gcc is None:
        return None
    out = Path(tempfile.mkdtemp(prefix="fakehd-")) / "libHD.so"
    subprocess.run([gcc, "-shared", "-fPIC", "-pthread", "-O1", "-Wall", "-Werror", "-o", str(out), str(SRC), "-lm"],
                   check=True)
    _BUILT["path"] = str(out)
    return str(out)


class Fake:
    """The fake's fakehd_* controls (same library instance as the binding: one process)."""

    def __init__(self, path: str) -> None:
        lib = self.lib = ctypes.CDLL(path)
        lib.fakehd_counter.restype = ctypes.c_long
        lib.fakehd_counter.argtypes = [ctypes.c_char_p]
        lib.fakehd_violations.restype = ctypes.c_char_p
        lib.fakehd_configure.argtypes = [ctypes.c_uint, ctypes.c_uint, ctypes.c_long]
        lib.fakehd_inject.argtypes = [ctypes.c_uint, ctypes.c_long, ctypes.c_long]
        lib.fakehd_fail.argtypes = [ctypes.c_char_p, ctypes.c_uint]
        lib.fakehd_push_error.argtypes = [ctypes.c_uint, ctypes.c_int]
        lib.fakehd_hold_angles.argtypes = [ctypes.c_double] * 3
        lib.fakehd_set_watchdog_ms.argtypes = [ctypes.c_long]

    def __getattr__(self, name):
        return getattr(self.lib, "fakehd_" + name)

    def counter(self, name: str) -> int:
        v = self.lib.fakehd_counter(name.encode())
        assert v != -1, name
        return v

    def violations(self) -> str:
        return self.lib.fakehd_violations().decode()

    def torques(self) -> tuple[list[float], list[float]]:
        s, a = (ctypes.c_double * 3)(), (ctypes.c_double * 3)()
        self.lib.fakehd_torque(s, a)
        return list(s), list(a)

    def wait_ticks(self, n: int = 20, timeout: float = 5.0) -> None:
        start = self.counter("ticks")
        deadline = time.monotonic() + timeout
        while self.counter("ticks") < start + n:
            if time.monotonic() > deadline:
                raise AssertionError("the fake scheduler did not run")
            time.sleep(0.002)

    def released(self) -> bool:
        """Everything the binding took is given back."""
        return (self.counter("initialized"), self.counter("scheduler_running"), self.counter("callbacks")) == (0, 0, 0)
