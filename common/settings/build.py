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
    limit = backends.backend(cfg.backend).torque_limit(cfg.device)
    if cfg.role == "master":
        return MasterCore(model, cfg.gains, cfg.thresholds, cfg.estimator_bandwidth_hz,
                          gravity_compensation=cfg.gravity_compensation, scheme=cfg.scheme, torque_limit=limit)
    return SlaveCore(model, cfg.gains, cfg.estimator_bandwidth_hz, cfg.hold_damping, scheme=cfg.scheme,
                     torque_limit=limit)


def build_device(cfg: SideConfig, scenario: Scenario | None, t0: float = 0.0) -> Device:
    """The device of ``cfg.backend``, built by its plug-in from its settings (a simulated one
    hosts the scenario's environment)."""
    return backends.backend(cfg.backend).build(cfg.device, cfg, scenario, t0)


def build_side(cfg: SideConfig, endpoint: Endpoint, device: Device, log: logging.Logger | None = None,
               script_start: str = "link_up") -> MasterSide | SlaveSide:
    core = build_core(cfg)
    if cfg.role == "master":
        return MasterSide(core, endpoint, device, log, script_start=script_start)
    return SlaveSide(core, endpoint, device, log)
