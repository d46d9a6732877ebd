"""Build one side (core, endpoint, device) from its settings and the scenario.

Shared by the daemons and the virtual runner so that both run the same objects with the
same settings.  The device comes from the HAL's registry by name: the simulated backend's
module is imported only when it is chosen; the environment it hosts (the scenario's
obstacles or operator) is built here from the scenario.
"""

from __future__ import annotations

import logging

from ..core.cores import MasterCore, SlaveCore
from ..core.protocol import Endpoint
from ..core.side import MasterSide, SlaveSide
from ..hal.device import Device, make_device
from ..hal.sim.environment import Obstacles, Operator
from .scenario import Scenario
from .side import SideConfig


def build_core(cfg: SideConfig) -> MasterCore | SlaveCore:
    model = cfg.model.build()  # the controller's model: the paper's, without the plant's error
    limit = (cfg.openhaptics if cfg.backend == "openhaptics" else cfg.simulated).torque_limit
    if cfg.role == "master":
        return MasterCore(model, cfg.gains, cfg.thresholds, cfg.estimator_bandwidth_hz,
                          gravity_compensation=cfg.gravity_compensation, scheme=cfg.scheme, torque_limit=limit)
    return SlaveCore(model, cfg.gains, cfg.estimator_bandwidth_hz, cfg.hold_damping, scheme=cfg.scheme,
                     torque_limit=limit)


def build_device(cfg: SideConfig, scenario: Scenario | None, t0: float = 0.0, clutch: bool | None = None) -> Device:
    """The device of ``cfg.backend``; a simulated one hosts the scenario's environment.  A
    master's device is put behind the clutch and feedback-gain layer (``common.hal.clutch``)
    when ``clutch`` is True (the daemons: the page or a button may use it at any time) or,
    when None, where the configuration asks for it (a gain below 1, a clutch schedule)."""
    device = _backend_device(cfg, scenario, t0)
    if cfg.role != "master":
        return device
    c = cfg.clutch
    if clutch or (clutch is None and (c.feedback_gain != 1.0 or c.schedule)):
        from ..hal.clutch import with_clutch
        return with_clutch(device, feedback_gain=c.feedback_gain, reengage_s=c.reengage_s, schedule=c.schedule)
    return device


def _backend_device(cfg: SideConfig, scenario: Scenario | None, t0: float) -> Device:
    me = scenario.model_error if scenario is not None else None
    sim = cfg.simulated
    if cfg.backend == "browser":
        b = cfg.browser
        plant = cfg.model.build(me.k_scale if me is not None else None)
        kwargs = me.friction(cfg.role) if me is not None else {}
        q0 = scenario.motion.start_position if scenario is not None else (0.0, 0.3, 0.3)
        return make_device("browser", plant=plant, q0=q0, rate_hz=cfg.rate_hz, substeps=sim.substeps,
                           encoder_quantum=sim.encoder_quantum, torque_limit=sim.torque_limit,
                           restitution=sim.restitution, stiffness=b.stiffness, damping=b.damping,
                           reach_m=b.reach_m, max_speed=b.max_speed, jump_m=b.jump_m, t0=t0, **kwargs)
    if cfg.backend == "openhaptics":
        oh = cfg.openhaptics
        from ..hal.openhaptics import JointMap
        return make_device("openhaptics", library=oh.library, device_name=oh.device_name,
                           torque_limit=oh.torque_limit,
                           joint_map=JointMap(oh.joint_sign, oh.joint_offset, oh.elbow),
                           watchdog_ms=oh.watchdog_ms, ramp_ms=oh.ramp_ms, recover_ms=oh.recover_ms,
                           calibration_timeout_s=oh.calibration_timeout_s, servo_rt_priority=oh.servo_rt_priority,
                           clutch_button=oh.clutch_button if cfg.role == "master" else 0)
    plant = cfg.model.build(me.k_scale if me is not None else None)
    if cfg.role == "master":
        if scenario is None:
            env = None
        elif scenario.operator_model == "reactive":
            from ..hal.sim.operator import reactive_from
            env = reactive_from(scenario.motion, scenario.hand, plant.params, scenario.reactive,
                                1.0 / cfg.rate_hz, scenario.duration_s)
        else:
            env = Operator(scenario.motion, scenario.hand, plant.params, resample_s=1.0 / cfg.rate_hz,
                           duration_s=scenario.duration_s)
        q0 = scenario.motion.start_position if scenario is not None else (0.0, 0.3, 0.3)
    else:
        env = Obstacles(scenario.obstacles) if scenario is not None else None
        q0 = scenario.slave_start if scenario is not None else (0.0, 0.3, 0.3)
    kwargs = {}
    if me is not None:
        kwargs = me.friction(cfg.role)  # (a device profile may give the two arms their own)
    return make_device("simulated", plant=plant, q0=q0, rate_hz=cfg.rate_hz, substeps=sim.substeps,
                       encoder_quantum=sim.encoder_quantum, torque_limit=sim.torque_limit,
                       restitution=sim.restitution,
                       environment=env, t0=t0, **kwargs)


def build_side(cfg: SideConfig, endpoint: Endpoint, device: Device, log: logging.Logger | None = None,
               script_start: str = "link_up") -> MasterSide | SlaveSide:
    core = build_core(cfg)
    if cfg.role == "master":
        return MasterSide(core, endpoint, device, log, script_start=script_start)
    return SlaveSide(core, endpoint, device, log)
