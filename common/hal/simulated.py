"""The ``simulated`` device backend's plug-in: its settings (``device.simulated``) and its
construction, a ``SimulatedOmni`` hosting the scenario's environment (the operator on the
master, the obstacles on the slave).  The simulator's modules are imported when it is built."""

from typing import Annotated, Any

import msgspec

from .backends import MAX_TORQUE, DeviceBackend
from .device import DEFAULT_ENCODER_QUANTUM, DEFAULT_TORQUE_LIMIT, Device

TorqueLimit = Annotated[float, msgspec.Meta(gt=0, le=MAX_TORQUE)]


class SimDeviceSettings(msgspec.Struct, frozen=True, forbid_unknown_fields=True):
    """``device.simulated``."""
    substeps: Annotated[int, msgspec.Meta(gt=0, le=64)] = 2
    encoder_quantum: Annotated[float, msgspec.Meta(ge=0, le=0.01)] = DEFAULT_ENCODER_QUANTUM
    torque_limit: tuple[TorqueLimit, TorqueLimit, TorqueLimit] = DEFAULT_TORQUE_LIMIT
    restitution: Annotated[float, msgspec.Meta(ge=0, le=1.0)] = 0.0


class SimulatedBackend(DeviceBackend):
    name = "simulated"
    settings_schema = SimDeviceSettings

    def build(self, settings: SimDeviceSettings, side: Any, scenario: Any, t0: float) -> Device:
        from .sim.environment import Obstacles, Operator
        from .sim.plant import SimulatedOmni
        me = scenario.model_error if scenario is not None else None
        plant = side.model.build(me.k_scale if me is not None else None)
        env: Any
        if side.role == "master":
            if scenario is None:
                env = None
            elif scenario.operator_model == "reactive":
                from .sim.operator import reactive_from
                env = reactive_from(scenario.motion, scenario.hand, plant.params, scenario.reactive,
                                    1.0 / side.rate_hz, scenario.duration_s)
            else:
                env = Operator(scenario.motion, scenario.hand, plant.params, resample_s=1.0 / side.rate_hz,
                               duration_s=scenario.duration_s)
            q0 = scenario.motion.start_position if scenario is not None else (0.0, 0.3, 0.3)
        else:
            env = Obstacles(scenario.obstacles) if scenario is not None else None
            q0 = scenario.slave_start if scenario is not None else (0.0, 0.3, 0.3)
        kwargs = me.friction(side.role) if me is not None else {}  # (a device profile may give the two arms their own)
        return SimulatedOmni(plant=plant, q0=q0, rate_hz=side.rate_hz, substeps=settings.substeps,
                             encoder_quantum=settings.encoder_quantum, torque_limit=settings.torque_limit,
                             restitution=settings.restitution, environment=env, t0=t0, **kwargs)

    def device_class(self) -> type[Device]:
        from .sim.plant import SimulatedOmni
        return SimulatedOmni


BACKEND = SimulatedBackend()
