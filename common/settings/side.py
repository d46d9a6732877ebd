"""Typed settings of one side, read from config/master.yaml or config/slave.yaml.

The schema (``MasterFile``, ``SlaveFile`` and their sections) is the file's keys with their
defaults and bounds, written once; ``load_side_config`` reads a file, and
``side_config_from_dict`` a mapping built by a program (a sweep's grid point), into the
``SideConfig`` the side is built from.  The YAML files use degrees where a person types
angles (keys ending in ``_deg``); everything in a ``SideConfig`` is SI.  The ``network``
section is handed back raw (``extra``) and read by ``common.settings.network`` with the
daemon's flags laid over it.
"""

from dataclasses import dataclass
from types import MappingProxyType
from pathlib import Path
from typing import Annotated, Any, Literal, Mapping

from msgspec import Meta, field

from ..core.control import Gains, Thresholds
from ..core.schemes import SchemeSettings, TdpaSettings, WaveSettings, scheme_names
from ..hal import backends
from ..hal.openhaptics_backend import OpenHapticsSettings
from ..hal.simulated import SimDeviceSettings
from ..model.dynamics import OmniParameters, PhantomOmni
from .reader import ConfigError, load_yaml
from .network import NETWORKS
from .schema import Origin, Schema, convert, default_of, overlay

ROLES = ("master", "slave")

Gain = Annotated[float, Meta(gt=0)]
HoldDamping = Annotated[float, Meta(ge=0, le=0.5)]
ThresholdDeg = Annotated[float, Meta(ge=0, le=45.0)]
Impedance = Annotated[float, Meta(gt=0, le=100.0)]
DriftGain = Annotated[float, Meta(ge=0, le=100.0)]
_TDPA, _WAVE = TdpaSettings(), WaveSettings()  # a scheme's defaults are its settings class's (common.core.schemes)


class ModelSettings(Schema, frozen=True):
    """``model``: the controller's model (the hats)."""
    constants: Literal["paper", "public_copy"] = "paper"
    coriolis: Literal["christoffel", "printed"] = "christoffel"

    def build(self, k_scale: tuple[float, ...] | None = None) -> PhantomOmni:
        params = OmniParameters.paper() if self.constants == "paper" else OmniParameters.public_copy()
        if k_scale is not None:
            params = params.scaled(k_scale)
        return PhantomOmni(params=params, coriolis_form=self.coriolis)


class TdpaSection(Schema, frozen=True):
    """``control.tdpa``."""
    passivity_control: bool = _TDPA.passivity_control
    drift_compensation: bool = _TDPA.drift_compensation
    drift_gain: DriftGain = _TDPA.drift_gain
    drift_max_speed: Annotated[float, Meta(ge=0, le=10.0)] = _TDPA.drift_max_speed

    def settings(self) -> TdpaSettings:
        return TdpaSettings(passivity_control=self.passivity_control, drift_compensation=self.drift_compensation,
                            drift_gain=self.drift_gain, drift_max_speed=self.drift_max_speed)


class WaveSection(Schema, frozen=True):
    """``control.wave``."""
    impedance: tuple[Impedance, Impedance, Impedance] = _WAVE.impedance
    filter_hz: Annotated[float, Meta(gt=0, le=1000.0)] = _WAVE.filter_hz
    drift_correction: bool = _WAVE.drift_correction
    drift_gain: DriftGain = _WAVE.drift_gain

    def settings(self) -> WaveSettings:
        return WaveSettings(impedance=self.impedance, filter_hz=self.filter_hz,
                            drift_correction=self.drift_correction, drift_gain=self.drift_gain)


class ClutchWindow(Schema, array_like=True, frozen=True):
    """One ``[start_s, duration_s]`` of ``control.clutch.schedule``."""
    start_s: Annotated[float, Meta(ge=0)]
    duration_s: Annotated[float, Meta(gt=0)]


class ClutchSection(Schema, frozen=True):
    """``control.clutch`` (master)."""
    reengage_s: Annotated[float, Meta(gt=0, le=10.0)] = 0.5
    schedule: tuple[ClutchWindow, ...] = ()    # from the link's first coming up


class SlaveControl(Schema, frozen=True):
    """``control`` of a slave (and the keys a master's shares)."""
    kp: tuple[Gain, Gain, Gain] = (400.0, 400.0, 400.0)
    kd: tuple[Gain, Gain, Gain] = (40.0, 40.0, 40.0)
    hold_damping: tuple[HoldDamping, HoldDamping, HoldDamping] = (0.01, 0.01, 0.005)
    scheme: Annotated[str, Meta(description="bilateral scheme")] = "paper"
    tdpa: TdpaSection = field(default_factory=TdpaSection)
    wave: WaveSection = field(default_factory=WaveSection)


class MasterControl(SlaveControl, frozen=True):
    """``control`` of a master."""
    threshold_deg: tuple[ThresholdDeg, ThresholdDeg, ThresholdDeg] = (3.0, 7.0, 7.0)
    gravity_compensation: Literal["thresholded", "always"] = "thresholded"
    feedback_gain: Annotated[float, Meta(ge=0, le=1.0, description="feedback gain (force scaling) 0..1")] = 1.0
    clutch: ClutchSection = field(default_factory=ClutchSection)


class Estimator(Schema, frozen=True):
    """``estimator``."""
    bandwidth_hz: Annotated[float, Meta(gt=0)] = 20.0


class SideFile(Schema, frozen=True):
    """A side's file (the keys both roles have)."""
    # ticks a second: whole
    rate_hz: Annotated[int, Meta(ge=10, le=20000, description="control rate, Hz")] = 1600
    estimator: Estimator = field(default_factory=Estimator)
    model: ModelSettings = field(default_factory=ModelSettings)
    device: dict[str, Any] = field(default_factory=dict)
    """``backend`` and each backend's section, converted into the backend's own schema."""
    network: dict[str, Any] = field(default_factory=dict)
    """read by ``common.settings.network`` (with the command line laid over it)."""


class DeviceChoice(Schema, frozen=True):
    """``device.backend`` (the other keys of ``device`` are the backends' sections)."""
    backend: Annotated[str, Meta(description="device backend")] = "simulated"


class NoSettings(Schema, frozen=True):
    """The section of a backend without settings (``settings_schema`` None): every key unknown."""


class MasterFile(SideFile, frozen=True):
    control: MasterControl = field(default_factory=MasterControl)


class SlaveFile(SideFile, frozen=True):
    control: SlaveControl = field(default_factory=SlaveControl)


SCHEMAS: dict[str, type[MasterFile] | type[SlaveFile]] = {"master": MasterFile, "slave": SlaveFile}


@dataclass(frozen=True)
class ClutchSettings:
    """The master's clutch and feedback gain (``common.hal.clutch``)."""
    feedback_gain: float
    reengage_s: float
    schedule: tuple[tuple[float, float], ...]   # [start_s, duration_s] from the link's first coming up


def _clutch(control: MasterControl) -> ClutchSettings:
    return ClutchSettings(feedback_gain=control.feedback_gain, reengage_s=control.clutch.reengage_s,
                          schedule=tuple((w.start_s, w.duration_s) for w in control.clutch.schedule))


@dataclass(frozen=True)
class SideConfig:
    """One side's settings as it is built from (frozen; a dataclass, so that a test or a
    study may ``dataclasses.replace`` a part)."""
    role: str
    path: str
    rate_hz: float
    gains: Gains
    thresholds: Thresholds
    estimator_bandwidth_hz: float
    hold_damping: tuple[float, float, float]
    gravity_compensation: str   # master: thresholded (eq 25 as printed) | always
    scheme: SchemeSettings
    model: ModelSettings
    backend: str
    devices: Mapping[str, Any]
    """Each registered backend's settings (``device.<name>``, its plug-in's schema), by name (read-only)."""
    clutch: ClutchSettings
    extra: Mapping[str, Mapping[str, Any]]
    """The sections handed back as read, checked, read-only (``network``: common.settings.network)."""

    @property
    def device(self) -> Any:
        """The chosen backend's settings."""
        return self.devices[self.backend]

    @property
    def simulated(self) -> SimDeviceSettings:
        return self.devices.get("simulated") or SimDeviceSettings()

    @property
    def openhaptics(self) -> OpenHapticsSettings:
        return self.devices.get("openhaptics") or OpenHapticsSettings()


def _check_gains(path: str, model: PhantomOmni, kp: tuple[float, ...], kd: tuple[float, ...],
                 torque_limit: tuple[float, ...]) -> None:
    """Physical bounds on the PD gains of eqs 16/24/25: the torque M_ii (Kp e + Kd e') asked
    for by a 1 degree error (Kp) or a 1 rad/s velocity error (Kd) must stay within the
    joint's torque limit, else the law saturates the motors on noise and stalls at the stops."""
    k = model.params.k
    m_max = (abs(k[0]) + abs(k[1]) + abs(k[2]) + abs(k[3]), k[5], k[6])  # the diagonal of M, at most
    for i in range(3):
        for key, gain, error, what in (("kp", kp, 0.017453292519943295, "a 1 degree error"),
                                       ("kd", kd, 1.0, "a 1 rad/s velocity error")):
            tau = m_max[i] * gain[i] * error
            if tau > torque_limit[i]:
                raise ConfigError(path, f"control.{key}[{i}]", f"{gain[i]:g} asks {tau:.3g} N*m for {what} on joint "
                                  f"{i + 1}, over its torque limit {torque_limit[i]:g} N*m: at most "
                                  f"{torque_limit[i] / (m_max[i] * error):.4g}")


def _devices(raw: dict[str, Any], role: str, source: str, backend: str | None) -> tuple[str, dict[str, Any]]:
    """``device``: the chosen backend (``backend``: ``--backend``, over ``device.backend``) and
    every registered backend's settings, each converted into its plug-in's schema."""
    sections = {k: v for k, v in raw.items() if k != "backend"}
    choice = convert({"backend": raw["backend"]} if "backend" in raw else {}, DeviceChoice, source, "device")
    origin = Origin(source, "device")
    if backend is not None:
        choice, flagged = overlay(choice, {"backend": backend}, {"backend": "--backend"})
        origin = flagged or origin
    # the registry's names (entry points omni_teleop.devices), read only where the file names
    # a backend, or has a section, outside this package's own
    names = backends.names(tuple(str(k) for k in sections) + (choice.backend,))
    for key in sections:
        if key not in names:
            raise ConfigError(source, f"device.{key}", "unknown field")
    allowed = [n for n in names if role in backends.backend(n).roles]
    if choice.backend not in allowed:
        raise origin.error("backend", f"must be one of {', '.join(allowed)}; got {choice.backend!r}")
    devices: dict[str, Any] = {}
    for name in names:
        schema = backends.backend(name).settings_schema or NoSettings
        devices[name] = convert(sections.get(name, {}), schema, source, f"device.{name}")
    return choice.backend, devices


def load_side_config(path: str | Path, role: str, *, rate_hz: float | None = None, scheme: str | None = None,
                     backend: str | None = None, feedback_gain: float | None = None) -> SideConfig:
    """Read a master or slave config (``path``; a shipped one, ``config/master.yaml``, from any
    directory).  ``rate_hz``: the command line's ``--rate-hz``, laid over the file's
    ``rate_hz``; ``scheme``: ``--scheme``, laid over ``control.scheme``; ``backend``:
    ``--backend`` over ``device.backend``; ``feedback_gain``: ``--feedback-gain`` over
    ``control.feedback_gain``."""
    return side_config_from_dict(load_yaml(path), role, source=str(path), rate_hz=rate_hz, scheme=scheme,
                                 backend=backend, feedback_gain=feedback_gain)


def side_config_from_dict(data: dict[str, Any], role: str, *, source: str = "<settings>",
                          rate_hz: float | None = None, scheme: str | None = None, backend: str | None = None,
                          feedback_gain: float | None = None) -> SideConfig:
    """A side's settings from a mapping as the YAML would give it (a sweep's grid point): the
    same checks as a file's, an error naming ``source`` (``"<sweep point 3>"``, or the file the
    mapping came from) and the field."""
    if role not in ROLES:
        raise ValueError(role)
    top = convert(data, SCHEMAS[role], source)
    if rate_hz is not None and float(rate_hz).is_integer():
        rate_hz = int(rate_hz)  # --rate-hz 1600 (a float flag) is the integer 1600
    top, _ = overlay(top, {"rate_hz": rate_hz}, {"rate_hz": "--rate-hz"})
    ctl = top.control
    if isinstance(ctl, MasterControl):
        ctl, _ = overlay(ctl, {"feedback_gain": feedback_gain}, {"feedback_gain": "--feedback-gain"})
    if ctl.scheme not in scheme_names():
        raise ConfigError(source, "control.scheme", f"must be one of {', '.join(scheme_names())}; got {ctl.scheme!r}")
    rate = float(top.rate_hz)
    bw = top.estimator.bandwidth_hz
    if bw >= rate / 2:
        raise ConfigError(source, "estimator.bandwidth_hz", f"must be below half the rate ({rate / 2} Hz), got {bw}")
    # the network section is read with the command line laid over it (common.settings.network);
    # checked here too, so that a mapping or a file loaded from Python is held to its schema
    convert(top.network, NETWORKS[role], source, "network")
    chosen, devices = _devices(top.device, role, source, backend)
    _check_gains(source, top.model.build(), ctl.kp, ctl.kd,
                 backends.backend(chosen).torque_limit(devices[chosen], devices))
    master = ctl if isinstance(ctl, MasterControl) else MasterControl()  # a slave: the master's defaults, unused
    schemes = SchemeSettings(name=scheme or ctl.scheme, tdpa=ctl.tdpa.settings(), wave=ctl.wave.settings())
    return SideConfig(role=role, path=source, rate_hz=rate, gains=Gains(ctl.kp, ctl.kd),
                      thresholds=Thresholds.degrees(*master.threshold_deg), estimator_bandwidth_hz=bw,
                      hold_damping=ctl.hold_damping, gravity_compensation=master.gravity_compensation,
                      scheme=schemes, model=top.model, backend=chosen, devices=MappingProxyType(devices),
                      clutch=_clutch(master), extra=MappingProxyType({"network": MappingProxyType(top.network)}))


def default_threshold_deg() -> tuple[float, float, float]:
    """The master's default thresholds, degrees (the schema's)."""
    return default_of(MasterControl, "threshold_deg")
