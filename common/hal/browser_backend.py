"""The ``browser`` device backend's plug-in (a master only): its settings (``device.browser``:
the page's address and the hand the page moves) and its construction, a ``BrowserOmni``
(``common.hal.browser``) on the simulated Omni's plant, with ``device.simulated``'s step,
encoders, limits and stops and the scenario's friction, as the simulated backend has them."""

from __future__ import annotations

from dataclasses import dataclass
from typing import Any

from .backends import DeviceBackend
from .device import Device, Vec3


@dataclass(frozen=True)
class BrowserSettings:
    http: tuple[str, int] = ("127.0.0.1", 18700)
    stiffness: float = 200.0          # N/m, the hand's spring at the tip
    damping: float = 5.0              # N*s/m
    reach_m: float = 0.03             # the spring stretched this far at most: |F| <= stiffness * reach
    max_speed: float = 0.5            # m/s, the goal's glide toward the pointer
    jump_m: float = 0.25              # a pointer this far from the goal is a jump: the hand lets go


class BrowserBackend(DeviceBackend):
    name = "browser"
    roles = ("master",)  # a person's hand drives it: nothing for a slave to follow

    def read_settings(self, section: Any) -> BrowserSettings:
        d = BrowserSettings()
        out = BrowserSettings(http=section.hostport("http", f"{d.http[0]}:{d.http[1]}"),
                              stiffness=section.number("stiffness", d.stiffness, positive=True, maximum=2000.0),
                              damping=section.number("damping", d.damping, nonneg=True, maximum=100.0),
                              reach_m=section.number("reach_m", d.reach_m, positive=True, maximum=0.1),
                              max_speed=section.number("max_speed", d.max_speed, positive=True, maximum=5.0),
                              jump_m=section.number("jump_m", d.jump_m, positive=True, maximum=1.0))
        section.done()
        return out

    def torque_limit(self, settings: BrowserSettings, devices: dict[str, Any]) -> Vec3:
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
