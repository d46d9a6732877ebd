"""HAL backend for a real Phantom Omni / Geomagic Touch through the OpenHaptics HD API (libHD).

The HD scheduler owns the device's servo loop: it calls our servo callback
from its own thread at the device rate.  Inside one frame
(hdBeginFrame/hdEndFrame, the only place the HD API allows device I/O) the
callback reads HD_CURRENT_JOINT_ANGLES and writes HD_CURRENT_JOINT_TORQUE
from the latest command.  ``read``/``write`` on the control loop's side only
exchange immutable tuples with the callback, which is safe under the GIL.

Units: the interface is SI (rad, N*m); OpenHaptics takes joint torque in
mN*m, converted here and nowhere else.

The library is found, in order, from the ``library`` argument (config key
``device.openhaptics.library``), the environment variable ``TELEOP_LIBHD``, and
the dynamic loader's search for ``libHD.so``.  A machine without it gets one
``DeviceError`` naming the library and those two settings.
"""

from __future__ import annotations

import ctypes
import math
import os
import time
from typing import Callable, Sequence

from .device import Device, DeviceError, JointReading, Lifecycle, Status

Vec3 = tuple[float, float, float]

# hdDefines.h (OpenHaptics 3.x)
HD_SUCCESS = 0x0000
HD_INVALID_HANDLE = 0xFFFFFFFF
HD_CURRENT_JOINT_ANGLES = 0x2100
HD_CURRENT_JOINT_TORQUE = 0x2703
HD_FORCE_OUTPUT = 0x4000
HD_CALIBRATION_OK = 0x5000
HD_CALIBRATION_NEEDS_UPDATE = 0x5001
HD_CALIBRATION_NEEDS_MANUAL_INPUT = 0x5002
HD_CALIBRATION_INKWELL = 1 << 2
HD_CALLBACK_DONE = 0
HD_CALLBACK_CONTINUE = 1
HD_DEFAULT_SCHEDULER_PRIORITY = (0xFFFF + 0) // 2

ERROR_NAMES = {
    0x0100: "HD_INVALID_ENUM", 0x0101: "HD_INVALID_VALUE", 0x0102: "HD_INVALID_OPERATION",
    0x0103: "HD_INVALID_INPUT_TYPE", 0x0104: "HD_BAD_HANDLE",
    0x0200: "HD_WARM_MOTORS", 0x0201: "HD_EXCEEDED_MAX_FORCE", 0x0202: "HD_EXCEEDED_MAX_FORCE_IMPULSE",
    0x0203: "HD_EXCEEDED_MAX_VELOCITY", 0x0204: "HD_FORCE_ERROR",
    0x0300: "HD_DEVICE_FAULT", 0x0301: "HD_DEVICE_ALREADY_INITIATED", 0x0302: "HD_COMM_ERROR",
    0x0303: "HD_COMM_CONFIG_ERROR", 0x0304: "HD_TIMER_ERROR",
    0x0400: "HD_ILLEGAL_BEGIN", 0x0401: "HD_ILLEGAL_END", 0x0402: "HD_FRAME_ERROR",
    0x0500: "HD_INVALID_PRIORITY", 0x0501: "HD_SCHEDULER_FULL", 0x0600: "HD_INVALID_LICENSE",
}

ENV_LIBRARY = "TELEOP_LIBHD"
CONFIG_KEY = "device.openhaptics.library"
NM_TO_MNM = 1000.0


class HDErrorInfo(ctypes.Structure):
    _fields_ = [("errorCode", ctypes.c_uint), ("internalErrorCode", ctypes.c_int), ("hHD", ctypes.c_uint)]


class HDError(DeviceError):
    """An HD API call reported an error through hdGetError."""

    def __init__(self, function: str, code: int, internal: int) -> None:
        self.function, self.code, self.internal = function, code, internal
        name = ERROR_NAMES.get(code, f"0x{code:04x}")
        super().__init__(f"OpenHaptics {function} failed: {name} (internal code {internal})")


SERVO_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_uint, ctypes.c_void_p)


class HDLibrary:
    """The ctypes binding: every function with argtypes, restype and an errcheck on hdGetError."""

    def __init__(self, path: str | None = None) -> None:
        candidates = [c for c in (path, os.environ.get(ENV_LIBRARY)) if c]
        if not candidates:
            candidates = ["libHD.so"]
        errors = []
        self.lib = None
        for cand in candidates:
            try:
                self.lib = ctypes.CDLL(cand)
                self.path = cand
                break
            except OSError as exc:
                errors.append(f"{cand}: {exc}")
        if self.lib is None:
            raise DeviceError(
                "cannot load the OpenHaptics HD library (" + "; ".join(errors) + "); install OpenHaptics "
                f"or point to libHD.so with the config key {CONFIG_KEY} or the environment variable {ENV_LIBRARY}")
        lib = self.lib
        try:
            self._get_error = lib.hdGetError
        except AttributeError:
            raise DeviceError(f"{self.path} is not the OpenHaptics HD library: no hdGetError") from None
        self._get_error.argtypes = []
        self._get_error.restype = HDErrorInfo
        u, vp, dp = ctypes.c_uint, ctypes.c_void_p, ctypes.POINTER(ctypes.c_double)
        sig = {
            "hdInitDevice": ([ctypes.c_char_p], u),
            "hdDisableDevice": ([u], None),
            "hdMakeCurrentDevice": ([u], None),
            "hdEnable": ([u], None),
            "hdDisable": ([u], None),
            "hdIsEnabled": ([u], ctypes.c_ubyte),
            "hdBeginFrame": ([u], None),
            "hdEndFrame": ([u], None),
            "hdGetDoublev": ([u, dp], None),
            "hdSetDoublev": ([u, dp], None),
            "hdStartScheduler": ([], None),
            "hdStopScheduler": ([], None),
            "hdScheduleAsynchronous": ([SERVO_CALLBACK, vp, ctypes.c_ushort], ctypes.c_ulong),
            "hdUnschedule": ([ctypes.c_ulong], None),
            "hdCheckCalibration": ([], ctypes.c_int),
            "hdUpdateCalibration": ([u], None),
            "hdGetErrorString": ([u], ctypes.c_char_p),
        }
        for name, (argtypes, restype) in sig.items():
            try:
                fn = getattr(lib, name)
            except AttributeError:
                raise DeviceError(f"{self.path} lacks {name}: not a usable OpenHaptics HD library") from None
            fn.argtypes = argtypes
            fn.restype = restype
            if name != "hdGetErrorString":
                fn.errcheck = self._errcheck
            setattr(self, name, fn)

    def _errcheck(self, result, func, args):
        info = self._get_error()
        if info.errorCode != HD_SUCCESS:
            raise HDError(func.__name__, info.errorCode, info.internalErrorCode)
        return result


class OpenHapticsOmni(Device):
    """HAL backend for a Phantom Omni through libHD (see module docstring)."""

    name = "openhaptics"

    def __init__(self, library: str | None = None, device_name: str = "Default Device",
                 torque_limit: Sequence[float] = (0.35, 0.35, 0.35),
                 clock: Callable[[], float] = time.monotonic) -> None:
        super().__init__(tuple(torque_limit))  # type: ignore[arg-type]
        self.hd = HDLibrary(library)
        self.device_name = device_name
        self.clock = clock
        self.handle: int | None = None
        self._sched: int | None = None
        self._callback = SERVO_CALLBACK(self._servo)  # kept referenced while scheduled
        self._angles_buf = (ctypes.c_double * 3)()
        self._torque_buf = (ctypes.c_double * 3)()
        self._cmd_mnm: Vec3 = (0.0, 0.0, 0.0)
        self._latest: tuple[float, Vec3] | None = None
        self._servo_error: str | None = None
        self.servo_ticks = 0
        self.calibration: int | None = None

    # -- servo thread --------------------------------------------------------------
    def _servo(self, _data) -> int:
        hd = self.hd
        try:
            hd.hdBeginFrame(self.handle)
            try:
                hd.hdGetDoublev(HD_CURRENT_JOINT_ANGLES, self._angles_buf)
                t = self._torque_buf
                t[0], t[1], t[2] = self._cmd_mnm
                hd.hdSetDoublev(HD_CURRENT_JOINT_TORQUE, t)
            finally:
                hd.hdEndFrame(self.handle)
        except Exception as exc:  # an exception must not cross into the C scheduler
            self._servo_error = str(exc)
            self._cmd_mnm = (0.0, 0.0, 0.0)
            return HD_CALLBACK_DONE
        a = self._angles_buf
        self._latest = (self.clock(), (a[0], a[1], a[2]))
        self.servo_ticks += 1
        return HD_CALLBACK_CONTINUE

    # -- lifecycle -----------------------------------------------------------------
    def _on_configure(self) -> None:
        name = None if self.device_name in (None, "", "Default Device") else self.device_name.encode()
        self.handle = self.hd.hdInitDevice(name)
        if self.handle == HD_INVALID_HANDLE:
            raise DeviceError(f"OpenHaptics hdInitDevice({self.device_name!r}) returned an invalid handle")
        self.calibration = self.hd.hdCheckCalibration()
        if self.calibration == HD_CALIBRATION_NEEDS_UPDATE:
            self.hd.hdUpdateCalibration(HD_CALIBRATION_INKWELL)
            self.calibration = self.hd.hdCheckCalibration()
        if self.calibration != HD_CALIBRATION_OK:
            try:
                self._release()
            except DeviceError:
                pass  # the calibration error is the one to report
            raise DeviceError("the device is not calibrated (hdCheckCalibration = "
                              f"0x{self.calibration:04x}); put the stylus in the inkwell and start again")
        self._sched = self.hd.hdScheduleAsynchronous(self._callback, None, HD_DEFAULT_SCHEDULER_PRIORITY)
        self.hd.hdStartScheduler()

    def _on_activate(self) -> None:
        self._cmd_mnm = (0.0, 0.0, 0.0)
        self.hd.hdEnable(HD_FORCE_OUTPUT)

    def _on_deactivate(self) -> None:
        self._cmd_mnm = (0.0, 0.0, 0.0)
        if self.handle is not None:
            self.hd.hdDisable(HD_FORCE_OUTPUT)

    def _on_shutdown(self) -> None:
        self._cmd_mnm = (0.0, 0.0, 0.0)
        self._release()

    def _release(self) -> None:
        hd = self.hd
        errors = []
        if self.handle is not None:
            for step in (lambda: hd.hdDisable(HD_FORCE_OUTPUT), hd.hdStopScheduler,
                         (lambda: hd.hdUnschedule(self._sched)) if self._sched is not None else None,
                         lambda: hd.hdDisableDevice(self.handle)):
                if step is None:
                    continue
                try:
                    step()
                except DeviceError as exc:  # keep going: shutdown must release everything it can
                    errors.append(str(exc))
        self.handle = None
        self._sched = None
        if errors:
            raise DeviceError("; ".join(errors))

    # -- hot path --------------------------------------------------------------
    def read(self, now: float) -> JointReading:
        if self._servo_error is not None and self.state is Lifecycle.ACTIVE:
            self._fault(self._servo_error)
        latest = self._latest
        if latest is None:
            return JointReading(now, (math.nan, math.nan, math.nan), Status.NOT_ACTIVE)
        if self.state is Lifecycle.FAULT:
            return JointReading(latest[0], latest[1], Status.FAULT)
        return JointReading(latest[0], latest[1], Status.OK if self.state is Lifecycle.ACTIVE else Status.NOT_ACTIVE)

    def write(self, tau: Vec3, now: float) -> Status:
        if self.state is not Lifecycle.ACTIVE:
            self._cmd_mnm = (0.0, 0.0, 0.0)
            self.applied = (0.0, 0.0, 0.0)
            return Status.FAULT if self.state is Lifecycle.FAULT else Status.NOT_ACTIVE
        clipped, status = self.saturate(tau)
        self.applied = clipped
        self._cmd_mnm = (clipped[0] * NM_TO_MNM, clipped[1] * NM_TO_MNM, clipped[2] * NM_TO_MNM)
        return status
