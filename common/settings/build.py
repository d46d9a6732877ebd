"""Build one side (core, endpoint, device) from its settings and the scenario.

Shared by the daemons and the virtual runner so that both run the same objects with the
same settings.  The device comes from the HAL's registry of plug-ins by name
(``common.hal.backends``, the entry points ``omni_teleop.devices``): each backend builds its
own device from its own settings, and its module is imported only when it is chosen.
"""

from __future__ import annotations

import logging

from ..core.cores import MasterCore, SlaveCore
from ..core.protocol import Endpoint
from ..core.side import MasterSide, SlaveSide
from ..hal import backends
from ..hal.device import Device
from .scenario import Scenario
from .side import SideConfig


def build_core(cfg: SideConfig) -> MasterCore | SlaveCore:
    model = cfg.model.build()  # the controller's model: the paper's, without the plant's error
    limit = backends.backend(cfg.backend).torque_limit(cfg.device, cfg.devices)
    if cfg.role == "master":
        return MasterCore(model, cfg.gains, cfg.thresholds, cfg.estimator_bandwidth_hz,
                          gravity_compensation=cfg.gravity_compensation, scheme=cfg.scheme, torque_limit=limit)
    return SlaveCore(model, cfg.gains, cfg.estimator_bandwidth_hz, cfg.hold_damping, scheme=cfg.scheme,
                     torque_limit=limit)


def build_device(cfg: SideConfig, scenario: Scenario | None, t0: float = 0.0, clutch: bool | None = None) -> Device:
    """The device of ``cfg.backend``, built by its plug-in from its settings (a simulated one
    hosts the scenario's environment).  A master's device is put behind the clutch and
    feedback-gain layer (``common.hal.clutch``) when ``clutch`` is True (the daemons: the page
    or a button may use it at any time) or, when None, where the configuration asks for it (a
    gain below 1, a clutch schedule)."""
    device = backends.backend(cfg.backend).build(cfg.device, cfg, scenario, t0)
    if cfg.role != "master":
        return device
    c = cfg.clutch
    if clutch or (clutch is None and (c.feedback_gain != 1.0 or c.schedule)):
        from ..hal.clutch import with_clutch
        return with_clutch(device, feedback_gain=c.feedback_gain, reengage_s=c.reengage_s, schedule=c.schedule)
    return device


def build_side(cfg: SideConfig, endpoint: Endpoint, device: Device, log: logging.Logger | None = None,
               script_start: str = "link_up") -> MasterSide | SlaveSide:
    core = build_core(cfg)
    if isinstance(core, MasterCore):
        return MasterSide(core, endpoint, device, log, script_start=script_start)
    return SlaveSide(core, endpoint, device, log)
