"""The OpenHaptics HD API (libHD) through ctypes: constants, the library's discovery and the
binding, with every function's argtypes, restype and an errcheck on hdGetError.

Facts of the API this module relies on (OpenHaptics 3 headers, usr/include/HD/hdDefines.h,
hdDevice.h, hdScheduler.h; the vendor's console examples ErrorHandling and Calibration):

* one process-wide error stack; ``hdGetError`` pops the most recent error first and gives
  ``HD_SUCCESS`` when it is empty.  While the scheduler runs, the servo thread drains it
  too (``_hdservo.c``), so an error popped here may be the servo's: a force error found by
  a call of this thread is counted as ``stray`` and not taken for that call's failure;
* force errors (``hduIsForceError``: warm motors, exceeded force or velocity, force error)
  are recovered by libHD; scheduler and communication errors (``hduIsSchedulerError``) are
  the fatal ones.

Library search, in order: the ``library`` argument (config key
``device.openhaptics.library``), ``$TELEOP_LIBHD``, the loader's ``libHD.so``, then the
versioned files ``libHD.so.3*`` where OpenHaptics installs them.
"""

from __future__ import annotations

import ctypes
import ctypes.util
import glob
import os

from .device import DeviceError

# hdDefines.h (OpenHaptics 3.x)
HD_SUCCESS = 0x0000
HD_INVALID_HANDLE = 0xFFFFFFFF
HD_CURRENT_JOINT_ANGLES = 0x2100
HD_DEVICE_MODEL_TYPE = 0x2501
HD_DEVICE_DRIVER_VERSION = 0x2502
HD_DEVICE_VENDOR = 0x2503
HD_DEVICE_SERIAL_NUMBER = 0x2504
HD_CALIBRATION_STYLE = 0x2555
HD_INSTANTANEOUS_UPDATE_RATE = 0x2601
HD_CURRENT_JOINT_TORQUE = 0x2703
HD_FORCE_OUTPUT = 0x4000
HD_CALIBRATION_OK = 0x5000
HD_CALIBRATION_NEEDS_UPDATE = 0x5001
HD_CALIBRATION_NEEDS_MANUAL_INPUT = 0x5002
HD_CALIBRATION_ENCODER_RESET = 1 << 0
HD_CALIBRATION_AUTO = 1 << 1
HD_CALIBRATION_INKWELL = 1 << 2
HD_CALLBACK_DONE = 0
HD_CALLBACK_CONTINUE = 1
HD_MAX_SCHEDULER_PRIORITY = 0xFFFF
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
CALIBRATION_NAMES = {HD_CALIBRATION_OK: "ok", HD_CALIBRATION_NEEDS_UPDATE: "needs update",
                     HD_CALIBRATION_NEEDS_MANUAL_INPUT: "needs manual input (stylus in the inkwell)"}
STYLE_NAMES = {HD_CALIBRATION_ENCODER_RESET: "encoder reset", HD_CALIBRATION_AUTO: "auto",
               HD_CALIBRATION_INKWELL: "inkwell"}
FORCE_ERRORS = frozenset(range(0x0200, 0x0205))
FATAL_ERRORS = frozenset((0x0300, 0x0302, 0x0303, 0x0304, 0x0500, 0x0501))
ENV_LIBRARY = "TELEOP_LIBHD"
CONFIG_KEY = "device.openhaptics.library"
DEVICE_NAMES = (None, "Default Device", "Default PHANToM")
"""What hdInitDevice is tried with when no name is configured: HD_DEFAULT_DEVICE (NULL),
then the default configuration names of the Touch and of the older PHANToM setups."""
VERSIONED_GLOBS = ("/usr/lib/libHD.so.3*", "/usr/lib64/libHD.so.3*", "/usr/lib/x86_64-linux-gnu/libHD.so.3*",
                   "/usr/local/lib/libHD.so.3*", "/opt/OpenHaptics/Developer/*/lib*/libHD.so*")


def error_name(code: int) -> str:
    return ERROR_NAMES.get(code, f"0x{code:04x}")


class HDErrorInfo(ctypes.Structure):
    _fields_ = [("errorCode", ctypes.c_uint), ("internalErrorCode", ctypes.c_int), ("hHD", ctypes.c_uint)]


class HDError(DeviceError):
    """An HD API call reported an error through hdGetError."""

    def __init__(self, function: str, code: int, internal: int, text: str | None = None) -> None:
        self.function, self.code, self.internal = function, code, internal
        detail = f", {text}" if text else ""
        super().__init__(f"OpenHaptics {function} failed: {error_name(code)} (internal code {internal}{detail})")


SCHEDULER_CALLBACK = ctypes.CFUNCTYPE(ctypes.c_uint, ctypes.c_void_p)


def library_candidates(path: str | None = None) -> list[str]:
    """Where the library is looked for, in order (see the module docstring)."""
    explicit = [c for c in (path, os.environ.get(ENV_LIBRARY)) if c]
    if explicit:
        return explicit
    found = ["libHD.so"]
    util = ctypes.util.find_library("HD")
    if util and util not in found:
        found.append(util)
    for pattern in VERSIONED_GLOBS:
        found.extend(sorted(glob.glob(pattern)))
    return found


class HDLibrary:
    """The ctypes binding: every function with argtypes, restype and an errcheck on hdGetError."""

    SIGNATURES = {
        "hdInitDevice": (["c_char_p"], "u"),
        "hdDisableDevice": (["u"], None),
        "hdMakeCurrentDevice": (["u"], None),
        "hdGetCurrentDevice": ([], "u"),
        "hdEnable": (["u"], None),
        "hdDisable": (["u"], None),
        "hdIsEnabled": (["u"], "c_ubyte"),
        "hdBeginFrame": (["u"], None),
        "hdEndFrame": (["u"], None),
        "hdGetDoublev": (["u", "dp"], None),
        "hdSetDoublev": (["u", "dp"], None),
        "hdGetIntegerv": (["u", "ip"], None),
        "hdGetString": (["u"], "c_char_p"),
        "hdStartScheduler": ([], None),
        "hdStopScheduler": ([], None),
        "hdScheduleAsynchronous": (["vp", "vp", "c_ushort"], "c_ulong"),
        "hdScheduleSynchronous": (["vp", "vp", "c_ushort"], None),
        "hdUnschedule": (["c_ulong"], None),
        "hdCheckCalibration": ([], "u"),
        "hdUpdateCalibration": (["u"], None),
        "hdGetErrorString": (["u"], "c_char_p"),
    }
    NO_ERRCHECK = {"hdGetErrorString", "hdGetCurrentDevice", "hdIsEnabled"}
    # what the backend can do without (a minimal build or fake of libHD): the doctor's
    # device strings, the style query (the Omni's inkwell style is assumed), the rest unused
    OPTIONAL = {"hdGetCurrentDevice", "hdIsEnabled", "hdGetIntegerv", "hdGetString", "hdScheduleSynchronous"}

    def __init__(self, path: str | None = None) -> None:
        errors = []
        self.lib = None
        for cand in library_candidates(path):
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
        self.stray_force_errors = 0
        """Force errors of the servo thread popped by a call of this thread (see module docstring)."""
        try:
            self._get_error = lib.hdGetError
        except AttributeError:
            raise DeviceError(f"{self.path} is not the OpenHaptics HD library: no hdGetError") from None
        self._get_error.argtypes = []
        self._get_error.restype = HDErrorInfo
        types = {"u": ctypes.c_uint, "vp": ctypes.c_void_p, "dp": ctypes.POINTER(ctypes.c_double),
                 "ip": ctypes.POINTER(ctypes.c_int), "c_char_p": ctypes.c_char_p, "c_ubyte": ctypes.c_ubyte,
                 "c_ushort": ctypes.c_ushort, "c_ulong": ctypes.c_ulong}
        for name, (argtypes, restype) in self.SIGNATURES.items():
            try:
                fn = getattr(lib, name)
            except AttributeError:
                if name in self.OPTIONAL:
                    setattr(self, name, None)
                    continue
                raise DeviceError(f"{self.path} lacks {name}: not a usable OpenHaptics HD library") from None
            fn.argtypes = [types[a] for a in argtypes]
            fn.restype = types[restype] if restype else None
            if name not in self.NO_ERRCHECK:
                fn.errcheck = self._errcheck
            setattr(self, name, fn)

    def address(self, name: str) -> int:
        """The C address of a libHD function, for the compiled servo callback."""
        return ctypes.cast(getattr(self.lib, name), ctypes.c_void_p).value

    def error_string(self, code: int) -> str:
        raw = self.hdGetErrorString(code)
        return raw.decode(errors="replace") if raw else ""

    def pop_errors(self, limit: int = 32) -> list[tuple[int, int]]:
        """Drain the error stack: (code, internal) pairs, newest first."""
        out = []
        for _ in range(limit):
            info = self._get_error()
            if info.errorCode == HD_SUCCESS:
                break
            out.append((info.errorCode, info.internalErrorCode))
        return out

    def _errcheck(self, result, func, args):
        own = []
        for code, internal in self.pop_errors():
            if code in FORCE_ERRORS:
                self.stray_force_errors += 1
            else:
                own.append((code, internal))
        if own:
            code, internal = own[0]
            raise HDError(func.__name__, code, internal, self.error_string(code))
        return result

    def get_string(self, what: int) -> str:
        if self.hdGetString is None:
            return "unknown (no hdGetString)"
        raw = self.hdGetString(what)
        return raw.decode(errors="replace") if raw else ""

    def calibration_style(self) -> int:
        """The style to use among those the device supports, as the vendor's Calibration
        example picks it: auto over inkwell over encoder reset."""
        if self.hdGetIntegerv is None:
            return HD_CALIBRATION_INKWELL  # the Omni's and the Touch's
        styles = ctypes.c_int(0)
        self.hdGetIntegerv(HD_CALIBRATION_STYLE, ctypes.byref(styles))
        for style in (HD_CALIBRATION_AUTO, HD_CALIBRATION_INKWELL, HD_CALIBRATION_ENCODER_RESET):
            if styles.value & style:
                return style
        raise DeviceError(f"the device reports no calibration style it supports (HD_CALIBRATION_STYLE = "
                          f"{styles.value})")
