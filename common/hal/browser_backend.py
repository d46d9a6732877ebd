"""The ``browser`` device backend's plug-in (a master only): its settings (``device.browser``:
the page's address and the hand the page moves) and its construction, a ``BrowserOmni``
(``common.hal.browser``) on the simulated Omni's plant, with ``device.simulated``'s step,
encoders, limits and stops and the scenario's friction, as the simulated backend has them."""

from typing import Annotated, Any, Mapping

import msgspec

from .backends import DeviceBackend, parse_hostport
from .device import Device, Vec3


class BrowserSettings(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """``device.browser``."""
    http: Annotated[str, msgspec.Meta(description="HOST:PORT of the browser page and its WebSocket")] = \
        "127.0.0.1:18700"
    stiffness: Annotated[float, msgspec.Meta(gt=0, le=2000.0)] = 200.0   # N/m, the hand's spring at the tip
    damping: Annotated[float, msgspec.Meta(ge=0, le=100.0)] = 5.0        # N*s/m
    reach_m: Annotated[float, msgspec.Meta(gt=0, le=0.1)] = 0.03   # the spring stretched this far at most
    max_speed: Annotated[float, msgspec.Meta(gt=0, le=5.0)] = 0.5  # m/s, the goal's glide toward the pointer
    jump_m: Annotated[float, msgspec.Meta(gt=0, le=1.0)] = 0.25    # a pointer this far from the goal: a jump

    def __post_init__(self) -> None:
        try:
            parse_hostport(self.http)
        except ValueError as exc:
            raise ValueError(f"http: {exc}") from None

    @property
    def address(self) -> tuple[str, int]:
        """``http`` as (host, port)."""
        return parse_hostport(self.http)


class BrowserBackend(DeviceBackend):
    name = "browser"
    roles = ("master",)  # a person's hand drives it: nothing for a slave to follow
    settings_schema = BrowserSettings

    def torque_limit(self, settings: BrowserSettings, devices: Mapping[str, Any]) -> Vec3:
        return devices["simulated"].torque_limit  # the plant's, device.simulated's

    def build(self, settings: BrowserSettings, side: Any, scenario: Any, t0: float) -> Device:
        from .browser import BrowserOmni
        me = scenario.model_error if scenario is not None else None
        sim = side.simulated
        plant = side.model.build(me.k_scale if me is not None else None)
        friction = me.friction(side.role) if me is not None else {}
        q0 = scenario.motion.start_position if scenario is not None else (0.0, 0.3, 0.3)
        b = settings
        return BrowserOmni(plant=plant, q0=q0, rate_hz=side.rate_hz, substeps=sim.substeps,
                           encoder_quantum=sim.encoder_quantum, torque_limit=sim.torque_limit,
                           restitution=sim.restitution, stiffness=b.stiffness, damping=b.damping,
                           reach_m=b.reach_m, max_speed=b.max_speed, jump_m=b.jump_m, t0=t0, **friction)

    def device_class(self) -> type[Device]:
        from .browser import BrowserOmni
        return BrowserOmni


BACKEND = BrowserBackend()
