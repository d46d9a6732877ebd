"""The ``openhaptics`` device backend's plug-in: its settings (``device.openhaptics``) and its
construction.  libHD's binding (``openhaptics``, ``hdapi``) is imported only when the backend
is built, so a machine without OpenHaptics reads these settings all the same."""

import math
from typing import Annotated, Any, Literal

import msgspec

from .backends import MAX_TORQUE, DeviceBackend
from .device import DEFAULT_TORQUE_LIMIT, Device

TorqueLimit = Annotated[float, msgspec.Meta(gt=0, le=MAX_TORQUE)]
Offset = Annotated[float, msgspec.Meta(le=180.0)]


class JointMapSettings(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """``device.openhaptics.joint_map``: libHD's joint angles a -> the model's q = sign * a + offset."""
    sign: tuple[float, float, float] = (1.0, 1.0, 1.0)
    offset_deg: tuple[Offset, Offset, Offset] = (0.0, 0.0, 0.0)
    elbow: Literal["absolute", "relative"] = "absolute"   # absolute (as libHD reports it) | relative

    def __post_init__(self) -> None:
        for i, v in enumerate(self.sign):
            if v not in (1.0, -1.0):
                raise ValueError(f"sign[{i}]: must be 1 or -1, got {v:g}")


class OpenHapticsSettings(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """``device.openhaptics``."""
    library: str | None = None        # path to libHD.so; else $TELEOP_LIBHD, else the loader's search
    device_name: str | None = None    # None: HD_DEFAULT_DEVICE
    torque_limit: tuple[TorqueLimit, TorqueLimit, TorqueLimit] = DEFAULT_TORQUE_LIMIT
    joint_map: JointMapSettings = msgspec.field(default_factory=JointMapSettings)
    # the servo ramps the torque to zero when not refreshed this long
    watchdog_ms: Annotated[float, msgspec.Meta(gt=0, le=200.0)] = 20.0
    ramp_ms: Annotated[float, msgspec.Meta(ge=0, le=1000.0)] = 20.0
    # torque back from zero over this after a device error
    recover_ms: Annotated[float, msgspec.Meta(ge=0, le=5000.0)] = 100.0
    calibration_timeout_s: Annotated[float, msgspec.Meta(gt=0, le=3600.0)] = 30.0
    # SCHED_FIFO for libHD's servo thread where it runs at ordinary priority
    servo_rt_priority: Annotated[int, msgspec.Meta(ge=0, le=99)] = 60
    # the master's clutch: HD_DEVICE_BUTTON_n of HD_CURRENT_BUTTONS (0: none)
    clutch_button: Annotated[int, msgspec.Meta(ge=0, le=4)] = 1

    @property
    def joint_sign(self) -> tuple[float, float, float]:
        return self.joint_map.sign

    @property
    def joint_offset(self) -> tuple[float, float, float]:
        """rad (the YAML's degrees)."""
        o = self.joint_map.offset_deg
        return (math.radians(o[0]), math.radians(o[1]), math.radians(o[2]))

    @property
    def elbow(self) -> str:
        return self.joint_map.elbow


class OpenHapticsBackend(DeviceBackend):
    name = "openhaptics"
    settings_schema = OpenHapticsSettings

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
