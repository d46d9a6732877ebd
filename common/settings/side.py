"""Typed settings of one side, read from config/master.yaml or config/slave.yaml.

The YAML files use degrees where a person types angles (keys ending in
``_deg``); everything here is converted to SI units on the way in.  The ``network``
section is read by ``common.settings.network``.
"""

from __future__ import annotations

import math
from dataclasses import dataclass, field
from pathlib import Path

from ..core.control import Gains, Thresholds
from ..core.schemes import SchemeSettings, scheme_names, TdpaSettings, WaveSettings
from ..hal.device import DEFAULT_ENCODER_QUANTUM, DEFAULT_TORQUE_LIMIT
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
class SimDeviceSettings:
    substeps: int = 2
    encoder_quantum: float = DEFAULT_ENCODER_QUANTUM
    torque_limit: tuple[float, float, float] = DEFAULT_TORQUE_LIMIT
    restitution: float = 0.0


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


@dataclass(frozen=True)
class BrowserSettings:
    """The ``browser`` backend: its page's address and the hand the page moves
    (``common.hal.browser``); the plant is the simulated one (``device.simulated``)."""
    http: tuple[str, int] = ("127.0.0.1", 18700)
    stiffness: float = 200.0          # N/m, the hand's spring at the tip
    damping: float = 5.0              # N*s/m
    reach_m: float = 0.03             # the spring stretched this far at most: |F| <= stiffness * reach
    max_speed: float = 0.5            # m/s, the goal's glide toward the pointer
    jump_m: float = 0.25              # a pointer this far from the goal is a jump: the hand lets go


@dataclass(frozen=True)
class ClutchSettings:
    """The master's clutch and feedback gain (``common.hal.clutch``)."""
    feedback_gain: float = 1.0
    reengage_s: float = 0.5
    schedule: tuple[tuple[float, float], ...] = ()   # [start_s, duration_s] from the link's first coming up


BACKEND_NAMES = ("simulated", "openhaptics", "browser")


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
    simulated: SimDeviceSettings = field(default_factory=SimDeviceSettings)
    openhaptics: OpenHapticsSettings = field(default_factory=OpenHapticsSettings)
    browser: BrowserSettings = field(default_factory=BrowserSettings)
    clutch: ClutchSettings = field(default_factory=ClutchSettings)
    extra: dict = field(default_factory=dict)


def _read_model(sec: Section) -> ModelSettings:
    m = ModelSettings(
        constants=sec.string("constants", "paper", choices=("paper", "public_copy")),
        coriolis=sec.string("coriolis", "christoffel", choices=("christoffel", "printed")),
    )
    sec.done()
    return m


MAX_TORQUE = 1.0  # N*m per joint: over twice what a Phantom Omni's motors give (about 0.45)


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


def _read_browser(dev: Section) -> BrowserSettings:
    from .network import _hostport
    b, B = dev.section("browser"), BrowserSettings()
    out = BrowserSettings(http=_hostport(b, "http", f"{B.http[0]}:{B.http[1]}"),
                          stiffness=b.number("stiffness", B.stiffness, positive=True, maximum=2000.0),
                          damping=b.number("damping", B.damping, nonneg=True, maximum=100.0),
                          reach_m=b.number("reach_m", B.reach_m, positive=True, maximum=0.1),
                          max_speed=b.number("max_speed", B.max_speed, positive=True, maximum=5.0),
                          jump_m=b.number("jump_m", B.jump_m, positive=True, maximum=1.0))
    b.done()
    return out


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
    backend = dev.string("backend", "simulated", choices=BACKEND_NAMES if role == "master" else BACKEND_NAMES[:2])
    sim = dev.section("simulated")
    sim_s = SimDeviceSettings(
        substeps=int(sim.number("substeps", 2, positive=True, integer=True, maximum=64)),
        encoder_quantum=sim.number("encoder_quantum", DEFAULT_ENCODER_QUANTUM, nonneg=True, maximum=0.01),
        torque_limit=sim.vector("torque_limit", default=list(DEFAULT_TORQUE_LIMIT), positive=True,
                                maximum=MAX_TORQUE),
        restitution=sim.number("restitution", 0.0, nonneg=True, maximum=1.0),
    )
    sim.done()
    oh = dev.section("openhaptics")
    jm = oh.section("joint_map")
    sign = jm.vector("sign", default=[1, 1, 1])
    for i, v in enumerate(sign):
        if v not in (1.0, -1.0):
            raise ConfigError(path, f"device.openhaptics.joint_map.sign[{i}]", f"must be 1 or -1, got {v:g}")
    joint_map = dict(joint_sign=sign, joint_offset=jm.vector("offset_deg", default=[0, 0, 0], maximum=180.0),
                     elbow=jm.string("elbow", "absolute", choices=("absolute", "relative")))
    jm.done()
    joint_map["joint_offset"] = tuple(math.radians(v) for v in joint_map["joint_offset"])
    OH = OpenHapticsSettings()  # its defaults
    oh_s = OpenHapticsSettings(
        library=oh.string("library", None),
        device_name=oh.string("device_name", None),
        torque_limit=oh.vector("torque_limit", default=list(DEFAULT_TORQUE_LIMIT), positive=True,
                               maximum=MAX_TORQUE),
        watchdog_ms=oh.number("watchdog_ms", OH.watchdog_ms, positive=True, maximum=200.0),
        ramp_ms=oh.number("ramp_ms", OH.ramp_ms, nonneg=True, maximum=1000.0),
        recover_ms=oh.number("recover_ms", OH.recover_ms, nonneg=True, maximum=5000.0),
        calibration_timeout_s=oh.number("calibration_timeout_s", OH.calibration_timeout_s, positive=True,
                                        maximum=3600.0),
        servo_rt_priority=int(oh.number("servo_rt_priority", OH.servo_rt_priority, nonneg=True, maximum=99,
                                        integer=True)),
        clutch_button=int(oh.number("clutch_button", OH.clutch_button, nonneg=True, maximum=4, integer=True)),
        **joint_map,
    )
    oh.done()
    browser = _read_browser(dev)
    dev.done()
    limit = (oh_s if backend == "openhaptics" else sim_s).torque_limit
    _check_gains(path, model.build(), kp, kd, limit)
    extra = {name: top.section(name) for name in extra_sections}  # handed back raw, checked by their reader
    top.done()
    return SideConfig(role=role, path=str(path), rate_hz=rate, gains=Gains(kp, kd), thresholds=thresholds,
                      estimator_bandwidth_hz=bw, hold_damping=hold, gravity_compensation=gravity, scheme=schemes,
                      model=model, backend=backend,
                      simulated=sim_s, openhaptics=oh_s, browser=browser, clutch=clutch, extra=extra)
