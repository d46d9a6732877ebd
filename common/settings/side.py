"""Typed settings of one side, read from config/master.yaml or config/slave.yaml.

The YAML files use degrees where a person types angles (keys ending in
``_deg``); everything here is converted to SI units on the way in.  The ``network``
section is read by ``common.settings.network``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path
from typing import Any

from ..core.control import Gains, Thresholds
from ..core.schemes import SchemeSettings, TdpaSettings, WaveSettings, scheme_names
from ..hal import backends
from ..hal.openhaptics_backend import OpenHapticsSettings
from ..hal.simulated import SimDeviceSettings
from ..model.dynamics import OmniParameters, PhantomOmni
from .reader import ConfigError, Section, load_yaml

ROLES = ("master", "slave")


@dataclass(frozen=True)
class ModelSettings:
    constants: str = "paper"          # paper | public_copy
    coriolis: str = "christoffel"     # christoffel | printed

    def build(self, k_scale: tuple[float, ...] | None = None) -> PhantomOmni:
        params = OmniParameters.paper() if self.constants == "paper" else OmniParameters.public_copy()
        if k_scale is not None:
            params = params.scaled(k_scale)
        return PhantomOmni(params=params, coriolis_form=self.coriolis)


@dataclass(frozen=True)
class ClutchSettings:
    """The master's clutch and feedback gain (``common.hal.clutch``)."""
    feedback_gain: float = 1.0
    reengage_s: float = 0.5
    schedule: tuple[tuple[float, float], ...] = ()   # [start_s, duration_s] from the link's first coming up


@dataclass(frozen=True)
class SideConfig:
    role: str
    path: str
    rate_hz: float = 1600.0
    gains: Gains = field(default_factory=lambda: Gains((400.0,) * 3, (40.0,) * 3))
    thresholds: Thresholds = field(default_factory=lambda: Thresholds.degrees(3, 7, 7))
    estimator_bandwidth_hz: float = 20.0
    hold_damping: tuple[float, float, float] = (0.01, 0.01, 0.005)
    gravity_compensation: str = "thresholded"   # master: thresholded (eq 25 as printed) | always
    scheme: SchemeSettings = field(default_factory=SchemeSettings)
    model: ModelSettings = field(default_factory=ModelSettings)
    backend: str = "simulated"
    devices: dict[str, Any] = field(default_factory=dict)
    """Each registered backend's settings (``device.<name>``, read by its plug-in), by name."""
    clutch: ClutchSettings = field(default_factory=ClutchSettings)
    extra: dict = field(default_factory=dict)

    @property
    def device(self) -> Any:
        """The chosen backend's settings."""
        return self.devices[self.backend] if self.backend in self.devices else \
            backends.backend(self.backend).read_settings(Section({}, self.path, f"device.{self.backend}"))

    @property
    def simulated(self) -> SimDeviceSettings:
        return self.devices.get("simulated") or SimDeviceSettings()

    @property
    def openhaptics(self) -> OpenHapticsSettings:
        return self.devices.get("openhaptics") or OpenHapticsSettings()


def _read_model(sec: Section) -> ModelSettings:
    m = ModelSettings(
        constants=sec.string("constants", "paper", choices=("paper", "public_copy")),
        coriolis=sec.string("coriolis", "christoffel", choices=("christoffel", "printed")),
    )
    sec.done()
    return m


def _check_gains(path, model: PhantomOmni, kp, kd, torque_limit) -> None:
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


def _read_scheme(ctl: Section, name: str | None) -> SchemeSettings:
    chosen = ctl.string("scheme", "paper", choices=scheme_names())
    td, T = ctl.section("tdpa"), TdpaSettings()  # the defaults are the settings classes' own
    tdpa = TdpaSettings(passivity_control=td.boolean("passivity_control", T.passivity_control),
                        drift_compensation=td.boolean("drift_compensation", T.drift_compensation),
                        drift_gain=td.number("drift_gain", T.drift_gain, nonneg=True, maximum=100.0),
                        drift_max_speed=td.number("drift_max_speed", T.drift_max_speed, nonneg=True, maximum=10.0))
    td.done()
    wv, W = ctl.section("wave"), WaveSettings()
    wave = WaveSettings(impedance=wv.vector("impedance", default=list(W.impedance), positive=True, maximum=100.0),
                        filter_hz=wv.number("filter_hz", W.filter_hz, positive=True, maximum=1000.0),
                        drift_correction=wv.boolean("drift_correction", W.drift_correction),
                        drift_gain=wv.number("drift_gain", W.drift_gain, nonneg=True, maximum=100.0))
    wv.done()
    return SchemeSettings(name=name or chosen, tdpa=tdpa, wave=wave)


def _read_clutch(ctl: Section) -> ClutchSettings:
    gain = ctl.number("feedback_gain", 1.0, nonneg=True, maximum=1.0)
    cl = ctl.section("clutch")
    reengage = cl.number("reengage_s", 0.5, positive=True, maximum=10.0)
    schedule = []
    for i, item in enumerate(cl.raw_list("schedule", [])):
        if (not isinstance(item, list) or len(item) != 2 or not all(isinstance(v, (int, float)) and
                                                                   not isinstance(v, bool) for v in item)
                or not (math.isfinite(item[0]) and math.isfinite(item[1]) and item[0] >= 0 and item[1] > 0)):
            raise cl.error(f"schedule[{i}]", f"must be [start_s >= 0, duration_s > 0], got {item!r}")
        schedule.append((float(item[0]), float(item[1])))
    cl.done()
    return ClutchSettings(feedback_gain=gain, reengage_s=reengage, schedule=tuple(schedule))


def load_side_config(path: str | Path, role: str, *, extra_sections: tuple[str, ...] = ("network",),
                     rate_hz: float | None = None, scheme: str | None = None, backend: str | None = None,
                     feedback_gain: float | None = None) -> SideConfig:
    """Read a master or slave config.  ``extra_sections`` are handed back raw (daemon settings).
    ``rate_hz``: the command line's ``--rate-hz``, laid over the file's ``rate_hz``; ``scheme``:
    ``--scheme``, laid over ``control.scheme``; ``backend``: ``--backend`` over
    ``device.backend``; ``feedback_gain``: ``--feedback-gain`` over ``control.feedback_gain``."""
    if role not in ROLES:
        raise ValueError(role)
    top = Section(load_yaml(path), path, overlay={"rate_hz": rate_hz}, overlay_names={"rate_hz": "--rate-hz"})
    rate = float(top.number("rate_hz", 1600, minimum=10, maximum=20000, integer=True))  # ticks a second: whole
    ctl = Section(top.section("control").data, path, "control", overlay={"feedback_gain": feedback_gain},
                  overlay_names={"feedback_gain": "--feedback-gain"})
    kp = ctl.vector("kp", default=[400.0, 400.0, 400.0], positive=True)
    kd = ctl.vector("kd", default=[40.0, 40.0, 40.0], positive=True)
    gravity = "thresholded"
    if role == "master":
        thr = ctl.vector("threshold_deg", default=[3.0, 7.0, 7.0], nonneg=True, maximum=45.0)
        thresholds = Thresholds.degrees(*thr)
        gravity = ctl.string("gravity_compensation", "thresholded", choices=("thresholded", "always"))
    else:
        thresholds = Thresholds.degrees(3, 7, 7)
    hold = ctl.vector("hold_damping", default=[0.01, 0.01, 0.005], nonneg=True, maximum=0.5)
    schemes = _read_scheme(ctl, scheme)
    clutch = _read_clutch(ctl) if role == "master" else ClutchSettings()
    ctl.done()
    est = top.section("estimator")
    bw = est.number("bandwidth_hz", 20.0, positive=True)
    est.done()
    if bw >= rate / 2:
        raise ConfigError(path, "estimator.bandwidth_hz", f"must be below half the rate ({rate / 2} Hz), got {bw}")
    model = _read_model(top.section("model"))
    dev = top.section("device")
    dev = Section(dev.data, path, dev.prefix, overlay={"backend": backend}, overlay_names={"backend": "--backend"})
    # the registry's names (entry points omni_teleop.devices), read only where the file names
    # a backend, or has a section, outside this package's own
    asked = tuple(str(k) for k in dev.data if k != "backend") + (str(dev.data.get("backend", "simulated")),)
    if backend is not None:
        asked += (backend,)
    names = backends.names(asked)
    chosen = dev.string("backend", "simulated", choices=tuple(n for n in names if role in backends.backend(n).roles))
    devices = {name: backends.backend(name).read_settings(dev.section(name)) for name in names}
    dev.done()
    _check_gains(path, model.build(), kp, kd, backends.backend(chosen).torque_limit(devices[chosen], devices))
    extra = {name: top.section(name) for name in extra_sections}  # handed back raw, checked by their reader
    top.done()
    return SideConfig(role=role, path=str(path), rate_hz=rate, gains=Gains(kp, kd), thresholds=thresholds,
                      estimator_bandwidth_hz=bw, hold_damping=hold, gravity_compensation=gravity, scheme=schemes,
                      model=model, backend=chosen, devices=devices, clutch=clutch, extra=extra)
