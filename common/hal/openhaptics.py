"""HAL backend for a real Phantom Omni / Geomagic Touch through the OpenHaptics HD API (libHD).

libHD's scheduler thread owns the servo loop.  The servo callback is C
(``common/hal/_hdservo.c``): one balanced frame per servo tick, no Python and no GIL; it
exchanges the latest reading and the latest command with ``read``/``write`` through
seqlocks, and ramps the torque to zero on its own when the command is not refreshed
(``watchdog_ms``), so a hung Python process cannot hold a torque on the device.

Lifecycle (every step unwinds what the earlier ones did when a later one fails):
configure: hdInitDevice, the calibration style, the servo callback scheduled, hdStartScheduler,
then calibration checked *by the running servo loop* (inside its frame, as the vendor's
Calibration example does from the servo thread) and updated when it needs it, for up to
``calibration_timeout_s``, with one message when it needs a person (stylus in the inkwell).
activate / deactivate: force output switched on / off by the servo thread, the command zeroed.
shutdown: force off, hdStopScheduler, hdUnschedule, hdDisable(HD_FORCE_OUTPUT), hdDisableDevice.

Errors: force errors (warm motors, exceeded velocity or force) are counted, logged at most
once a second, and the servo restarts the torque from zero; fatal ones (communication,
scheduler, device fault) move the device to FAULT with the reason, so the side falls back
to its safe state.

Units and joints: the interface is SI (rad, N*m) in the model's joint convention;
OpenHaptics takes joint torque in mN*m in its own.  ``JointMap`` converts at this edge
and nowhere else (docs/openhaptics.md).
"""

from __future__ import annotations

import importlib
import logging
import math
import time
from dataclasses import dataclass
from typing import ClassVar, Sequence

from . import hdapi
from .device import Device, DeviceError, JointReading, Lifecycle, Status
from .hdapi import HDLibrary, error_name

Vec3 = tuple[float, float, float]
NM_TO_MNM = 1000.0
STALE_READING_S = 0.25
"""A reading this old means the servo loop stopped (libHD runs it at 1 kHz): FAULT."""
ELBOW_CONVENTIONS = ("absolute", "relative")


@dataclass(frozen=True)
class JointMap:
    """The device's joint angles a (libHD's HD_CURRENT_JOINT_ANGLES) to the model's q:
    q = sign * (E a) + offset, with E the identity when the device reports the elbow
    absolutely, as libHD does (``elbow: absolute``), or q3 = a3 + a2 for a device whose
    third angle is relative to the upper arm (``elbow: relative``).  Torque follows by
    virtual work: tau_device = E^T (sign * tau_model)."""

    sign: Vec3 = (1.0, 1.0, 1.0)
    offset: Vec3 = (0.0, 0.0, 0.0)
    elbow: str = "absolute"

    def __post_init__(self) -> None:
        if len(self.sign) != 3 or any(s not in (1.0, -1.0) for s in self.sign):
            raise DeviceError(f"joint_map.sign must be three of +1 or -1, got {self.sign}")
        if len(self.offset) != 3 or not all(math.isfinite(v) for v in self.offset):
            raise DeviceError(f"joint_map.offset must be three finite numbers (rad), got {self.offset}")
        if self.elbow not in ELBOW_CONVENTIONS:
            raise DeviceError(f"joint_map.elbow must be one of {', '.join(ELBOW_CONVENTIONS)}, got {self.elbow!r}")

    def to_model(self, a0: float, a1: float, a2: float) -> Vec3:
        s, c = self.sign, self.offset
        if self.elbow == "relative":
            a2 = a2 + a1
        return (s[0] * a0 + c[0], s[1] * a1 + c[1], s[2] * a2 + c[2])

    def torque_to_device(self, t0: float, t1: float, t2: float) -> Vec3:
        s = self.sign
        u0, u1, u2 = s[0] * t0, s[1] * t1, s[2] * t2
        if self.elbow == "relative":
            u1 = u1 + u2
        return (u0, u1, u2)

    def device_limits(self, limit: Vec3) -> Vec3:
        """The most each device joint can be asked for when each model joint is within
        ``limit``: the servo's own clamp, a last line independent of the Python side."""
        if self.elbow == "relative":
            return (limit[0], limit[1] + limit[2], limit[2])
        return limit


def _servo_module():
    try:
        return importlib.import_module(__package__ + "._hdservo")
    except ImportError as exc:
        raise DeviceError("the openhaptics backend needs its compiled servo callback common.hal._hdservo "
                          f"({exc}); install with a C compiler present: pip install -e . (or make)") from None


class OpenHapticsOmni(Device):
    """HAL backend for a Phantom Omni through libHD (see module docstring)."""

    name: ClassVar[str] = "openhaptics"

    def __init__(self, library: str | None = None, device_name: str | None = None,
                 torque_limit: Sequence[float] = (0.35, 0.35, 0.35), joint_map: JointMap | None = None,
                 watchdog_ms: float = 20.0, ramp_ms: float = 20.0, recover_ms: float = 100.0,
                 calibration_timeout_s: float = 30.0, servo_rt_priority: int = 60,
                 log: logging.Logger | None = None, clutch_button: int = 1) -> None:
        super().__init__(tuple(torque_limit))  # type: ignore[arg-type]
        self.servo = _servo_module()
        self.hd = HDLibrary(library)
        self.device_name = device_name or None
        self.joint_map = joint_map or JointMap()
        self.watchdog_s, self.ramp_s, self.recover_s = watchdog_ms / 1000.0, ramp_ms / 1000.0, recover_ms / 1000.0
        self.calibration_timeout_s = calibration_timeout_s
        self.servo_rt_priority = servo_rt_priority
        if clutch_button not in (0, 1, 2, 3, 4):
            raise DeviceError(f"clutch_button must be 0 (none) or 1..4, got {clutch_button!r}")
        # HD_DEVICE_BUTTON_n is bit n-1 of HD_CURRENT_BUTTONS (hdDefines.h); the servo reads it each frame
        self.clutch_mask = (1 << (clutch_button - 1)) if clutch_button else 0
        self.log = log or logging.getLogger("teleop.device.openhaptics")
        self.handle: int | None = None
        self._sched: int | None = None
        self._scheduler_started = False
        self.calibration: int | None = None
        self.calibration_style: int | None = None
        self._force_errors_seen = 0
        self._next_error_log = 0.0

    # -- lifecycle -----------------------------------------------------------------
    def _on_configure(self) -> None:
        try:
            self._open()
        except BaseException:
            try:
                self._release()
            except DeviceError as exc:  # the first failure is the one to report
                self.log.error("while unwinding a failed configure: %s", exc)
            raise

    def _open(self) -> None:
        hd, servo = self.hd, self.servo
        name = self.device_name.encode() if self.device_name else None
        self.handle = hd.hdInitDevice(name)
        if self.handle == hdapi.HD_INVALID_HANDLE:
            raise DeviceError(f"OpenHaptics hdInitDevice({self.device_name!r}) returned an invalid handle")
        hd.hdMakeCurrentDevice(self.handle)
        self.calibration_style = hd.calibration_style()
        if self.calibration_style == hdapi.HD_CALIBRATION_ENCODER_RESET and \
                hd.hdCheckCalibration() != hdapi.HD_CALIBRATION_OK:
            raise DeviceError("the device needs an encoder-reset calibration, done by a person before the "
                              "servo loop runs: place the arm at its reset position and run teleop-doctor")
        servo.bind(begin=hd.address("hdBeginFrame"), end=hd.address("hdEndFrame"),
                   get_doublev=hd.address("hdGetDoublev"), set_doublev=hd.address("hdSetDoublev"),
                   get_error=hd.address("hdGetError"), enable=hd.address("hdEnable"),
                   disable=hd.address("hdDisable"), check_calibration=hd.address("hdCheckCalibration"),
                   update_calibration=hd.address("hdUpdateCalibration"), handle=self.handle,
                   get_integerv=hd.address("hdGetIntegerv") if hd.hdGetIntegerv is not None else None)
        lim = self.joint_map.device_limits(self.torque_limit)
        servo.configure(timeout_s=self.watchdog_s, ramp_s=self.ramp_s, recover_s=self.recover_s,
                        limit_mnm=tuple(v * NM_TO_MNM for v in lim), calibration_style=self.calibration_style,
                        rt_priority=self.servo_rt_priority)
        self._sched = hd.hdScheduleAsynchronous(servo.callback_address(), None, hdapi.HD_MAX_SCHEDULER_PRIORITY)
        hd.hdStartScheduler()
        self._scheduler_started = True
        self._wait_first_reading()
        self._calibrate()

    def _wait_first_reading(self, timeout: float = 2.0) -> None:
        deadline = time.monotonic() + timeout
        while self.servo.latest() is None:
            self._check_fatal()
            if time.monotonic() > deadline:
                raise DeviceError(f"the OpenHaptics servo loop did not run within {timeout:g} s of hdStartScheduler")
            time.sleep(0.002)

    def check_calibration(self, timeout: float = 1.0) -> int:
        """One calibration check by the running servo loop (updated there when libHD asks)."""
        self.servo.request_calibration_check()
        deadline = time.monotonic() + timeout
        while self.servo.calibration_pending():
            self._check_fatal()
            if time.monotonic() > deadline:
                raise DeviceError(f"the OpenHaptics servo loop did not check the calibration within {timeout:g} s")
            time.sleep(0.001)
        self._check_fatal()
        self.calibration = self.servo.stats()["calibration"]
        return self.calibration

    def _calibrate(self) -> None:
        deadline = time.monotonic() + self.calibration_timeout_s
        told = False
        while True:
            status = self.check_calibration()
            if status == hdapi.HD_CALIBRATION_OK:
                self.log.info("OpenHaptics calibration ok (%s style)", hdapi.STYLE_NAMES.get(self.calibration_style))
                return
            if status == hdapi.HD_CALIBRATION_NEEDS_MANUAL_INPUT and not told:
                self.log.warning("OpenHaptics: calibration needs a person: put the stylus in the inkwell "
                                 "(waiting up to %g s)", self.calibration_timeout_s)
                told = True
            if time.monotonic() > deadline:
                what = hdapi.CALIBRATION_NAMES.get(status, f"0x{status:04x}")
                raise DeviceError(f"the device is not calibrated after {self.calibration_timeout_s:g} s "
                                  f"(hdCheckCalibration: {what}): put the stylus in the inkwell and start again")
            time.sleep(0.01)

    def _check_fatal(self) -> None:
        st = self.servo.stats()
        if st["fatal"]:
            code = st["fatal"]
            raise DeviceError(f"OpenHaptics servo loop: {error_name(code)} (internal code {st['fatal_internal']}, "
                              f"{self.hd.error_string(code)})")

    def _on_activate(self) -> None:
        self._check_fatal()
        self.servo.set_command(0.0, 0.0, 0.0)
        self.servo.request_force_output(True)

    def _on_deactivate(self) -> None:
        if self.handle is not None:
            self.servo.set_command(0.0, 0.0, 0.0)
            self.servo.request_force_output(False)
        self.applied = (0.0, 0.0, 0.0)

    def _on_shutdown(self) -> None:
        self._release()

    def _release(self) -> None:
        """Unwind whatever was done, in the vendor examples' order, each step whatever the
        earlier ones did: forces off, scheduler stopped, callback unscheduled, device disabled."""
        hd = self.hd
        errors = []
        steps = []
        if self.handle is not None:
            self.servo.set_command(0.0, 0.0, 0.0)
            self.servo.request_force_output(False)
            if self._scheduler_started:
                steps.append(("hdStopScheduler", hd.hdStopScheduler))
            if self._sched is not None:
                steps.append(("hdUnschedule", lambda: hd.hdUnschedule(self._sched)))
            steps.append(("hdDisable", lambda: hd.hdDisable(hdapi.HD_FORCE_OUTPUT)))
            steps.append(("hdDisableDevice", lambda: hd.hdDisableDevice(self.handle)))
        for _, step in steps:
            try:
                step()
            except DeviceError as exc:  # keep going: shutdown must release everything it can
                errors.append(str(exc))
        self.handle = None
        self._sched = None
        self._scheduler_started = False
        self.applied = (0.0, 0.0, 0.0)
        if errors:
            raise DeviceError("; ".join(errors))

    # -- hot path --------------------------------------------------------------
    def read(self, now: float) -> JointReading:
        latest = self.servo.latest() if self.handle is not None else None
        if latest is None:
            return JointReading(now, (math.nan, math.nan, math.nan), Status.NOT_ACTIVE)
        t, a0, a1, a2 = latest[0], latest[1], latest[2], latest[3]
        q = self.joint_map.to_model(a0, a1, a2)
        if self.state is Lifecycle.ACTIVE:
            self._watch(now, t)
        if self.state is Lifecycle.FAULT:
            return JointReading(t, q, Status.FAULT)
        return JointReading(t, q, Status.OK if self.state is Lifecycle.ACTIVE else Status.NOT_ACTIVE)

    def button_pressed(self) -> bool:
        """The stylus's clutch button (``clutch_button``) as the servo's last frame read it."""
        return self.clutch_mask != 0 and self.handle is not None and bool(self.servo.buttons() & self.clutch_mask)

    def _watch(self, now: float, t_reading: float) -> None:
        code, seen = self.servo.health()
        if code:
            reason = f"OpenHaptics {error_name(code)} ({self.hd.error_string(code)})"
            self.log.error("%s: fatal, the side goes to its safe state", reason)
            self._fault(reason)
            return
        if now - t_reading > STALE_READING_S:
            self.log.error("OpenHaptics servo loop stalled: last reading %.0f ms old", (now - t_reading) * 1e3)
            self._fault(f"OpenHaptics servo loop stalled ({(now - t_reading) * 1e3:.0f} ms without a reading)")
            return
        if seen != self._force_errors_seen:
            self._force_errors_seen = seen
            if now >= self._next_error_log:
                self._next_error_log = now + 1.0
                st = self.servo.stats()
                counts = ", ".join(f"{error_name(c)} x{n}" for c, n in st["force_errors"].items() if n)
                self.log.warning("OpenHaptics device errors so far: %s; libHD recovers, the torque restarts "
                                 "from zero over %.0f ms", counts, self.recover_s * 1e3)

    def write(self, tau: Vec3, now: float) -> Status:
        if self.state is not Lifecycle.ACTIVE:
            if self.handle is not None:
                self.servo.set_command(0.0, 0.0, 0.0)
            self.applied = (0.0, 0.0, 0.0)
            return Status.FAULT if self.state is Lifecycle.FAULT else Status.NOT_ACTIVE
        clipped, status = self.saturate(tau)
        self.applied = clipped
        u0, u1, u2 = self.joint_map.torque_to_device(*clipped)
        self.servo.set_command(u0 * NM_TO_MNM, u1 * NM_TO_MNM, u2 * NM_TO_MNM)
        return status

    def diagnostics(self) -> dict:
        st = self.servo_stats()
        st["force_errors"] = {error_name(c): n for c, n in st["force_errors"].items()}
        st["last_error"], st["fatal"] = error_name(st["last_error"]), error_name(st["fatal"])
        st["calibration"] = hdapi.CALIBRATION_NAMES.get(st["calibration"], st["calibration"])
        return {**st, "fault": self.last_fault}

    def servo_stats(self) -> dict:
        """The servo thread's counters (ticks, torque frames, slowest callback, errors)."""
        st = dict(self.servo.stats())
        st["stray_force_errors"] = self.hd.stray_force_errors
        return st
