"""The ``openhaptics`` device backend's plug-in: its settings (``device.openhaptics``) and its
construction.  libHD's binding (``openhaptics``, ``hdapi``) is imported only when the backend
is built, so a machine without OpenHaptics reads these settings all the same."""

from __future__ import annotations

import math
from dataclasses import dataclass
from typing import Any

from .backends import MAX_TORQUE, DeviceBackend
from .device import DEFAULT_TORQUE_LIMIT, Device


@dataclass(frozen=True)
class OpenHapticsSettings:
    library: str | None = None        # path to libHD.so; else $TELEOP_LIBHD, else the loader's search
    device_name: str | None = None    # None: HD_DEFAULT_DEVICE
    torque_limit: tuple[float, float, float] = DEFAULT_TORQUE_LIMIT
    joint_sign: tuple[float, float, float] = (1.0, 1.0, 1.0)
    joint_offset: tuple[float, float, float] = (0.0, 0.0, 0.0)   # rad
    elbow: str = "absolute"           # absolute (as libHD reports it) | relative
    watchdog_ms: float = 20.0         # the servo ramps the torque to zero when not refreshed this long
    ramp_ms: float = 20.0
    recover_ms: float = 100.0         # torque back from zero over this after a device error
    calibration_timeout_s: float = 30.0
    servo_rt_priority: int = 60       # SCHED_FIFO for libHD's servo thread where it runs at ordinary priority
    clutch_button: int = 1            # the master's clutch: HD_DEVICE_BUTTON_n of HD_CURRENT_BUTTONS (0: none)


class OpenHapticsBackend(DeviceBackend):
    name = "openhaptics"

    def read_settings(self, section: Any) -> OpenHapticsSettings:
        oh = section
        jm = oh.section("joint_map")
        sign = jm.vector("sign", default=[1, 1, 1])
        for i, v in enumerate(sign):
            if v not in (1.0, -1.0):
                raise jm.error(f"sign[{i}]", f"must be 1 or -1, got {v:g}")
        offset = jm.vector("offset_deg", default=[0, 0, 0], maximum=180.0)
        elbow = jm.string("elbow", "absolute", choices=("absolute", "relative"))
        jm.done()
        d = OpenHapticsSettings()  # its defaults
        out = OpenHapticsSettings(
            library=oh.string("library", None),
            device_name=oh.string("device_name", None),
            torque_limit=oh.vector("torque_limit", default=list(d.torque_limit), positive=True, maximum=MAX_TORQUE),
            joint_sign=sign, joint_offset=(math.radians(offset[0]), math.radians(offset[1]), math.radians(offset[2])),
            elbow=elbow,
            watchdog_ms=oh.number("watchdog_ms", d.watchdog_ms, positive=True, maximum=200.0),
            ramp_ms=oh.number("ramp_ms", d.ramp_ms, nonneg=True, maximum=1000.0),
            recover_ms=oh.number("recover_ms", d.recover_ms, nonneg=True, maximum=5000.0),
            calibration_timeout_s=oh.number("calibration_timeout_s", d.calibration_timeout_s, positive=True,
                                            maximum=3600.0),
            servo_rt_priority=int(oh.number("servo_rt_priority", d.servo_rt_priority, nonneg=True, maximum=99,
                                            integer=True)),
            clutch_button=int(oh.number("clutch_button", d.clutch_button, nonneg=True, maximum=4, integer=True)),
        )
        oh.done()
        return out

    def build(self, settings: OpenHapticsSettings, side: Any, scenario: Any, t0: float) -> Device:
        from .openhaptics import JointMap, OpenHapticsOmni
        oh = settings
        return OpenHapticsOmni(library=oh.library, device_name=oh.device_name, torque_limit=oh.torque_limit,
                               joint_map=JointMap(oh.joint_sign, oh.joint_offset, oh.elbow),
                               watchdog_ms=oh.watchdog_ms, ramp_ms=oh.ramp_ms, recover_ms=oh.recover_ms,
                               calibration_timeout_s=oh.calibration_timeout_s,
                               servo_rt_priority=oh.servo_rt_priority,
                               clutch_button=oh.clutch_button if side.role == "master" else 0)

    def device_class(self) -> type[Device]:
        from .openhaptics import OpenHapticsOmni
        return OpenHapticsOmni


BACKEND = OpenHapticsBackend()
